"""Nearest-neighbour search over the matching features (motion matching's "search").

The database is a matrix of features (N, D), already normalised and weighted, so the
matching cost of frame i for a query q is the squared Euclidean distance
``sum((features[i] - q) ** 2)``. Rows masked out by ``candidate_mask`` (e.g. frames whose
future trajectory window runs past the end of their clip) are never returned, and a query
may exclude half-open frame ranges (the neighbourhood of the frame now playing).

Exact methods, which return the same frame for every query:

- ``'brute'``: one vectorised scan over every candidate row (a matrix-vector product, then
  an exact re-costing of the near-ties).
- ``'boxes'``: two-level bounding boxes after Daniel Holden's (orangeduck, Motion-Matching):
  the candidate rows are laid out in cells of a k-d partition of the features (``kd_order``:
  median splits along the widest principal axis), small boxes of 16 rows grouped into large
  boxes of 256, each box bounded along the principal axes. Holden cuts consecutive frames
  instead (benchmarks/search_variants.py's ``time_order``, for comparison); on a database of many similar takes
  (a capture's repeats, the tiled benchmark database) time boxes overlap each other and
  prune little, the k-d cells hold the similar poses of every take together. The lower
  bounds of all large boxes are computed at once (vectorised) and sorted; the small boxes
  of the SEED_LARGE_BOXES most promising large boxes are queued by ascending bound and
  scanned in growing batches (the first FIRST_SCAN_BOXES give a first best), until the
  best cost is below the next lower bound; a large box whose bound can still beat the best
  adds its small boxes to the queue. A search is a few dozen NumPy calls whatever the
  database's size (no Python loop over boxes or ranges but the exclusions' slices), so
  their fixed cost, not the rows scanned, dominates. Large boxes leave out the dims in which they span
  more than LOOSE_EXTENT_STDS standard deviations: those add almost nothing to the bound,
  and a bound over fewer dims is still a lower bound.

A k-d tree (scipy's cKDTree) is about as fast as the boxes on 27-D motion features with the
current neighbourhood excluded; benchmarks/search_variants.py keeps it for comparison
(benchmarks/bench_search.py).

``'auto'`` scans by brute force up to ``AUTO_BRUTE_MAX_ROWS`` candidate rows and uses the
boxes above. The brute scan ranks rows with one BLAS matrix-vector product and re-costs
exactly only the rows within rounding of the best; it is the simplest exact method and the
fastest on the bundled database (about 7k candidate rows); the k-d boxes win from a few
tens of thousands (benchmarks/bench_search.py, bench_scale_database.py).

Ties: among rows of equal cost the lowest frame index is returned by every method. Every
method computes a row's cost with ``squared_distance`` on the same float32 row (bit-identical
whatever the batch shape), and lower bounds are only compared with a relative slack, so the
pruning can never drop the true nearest row.

Row costs: a query may add a non-negative cost per frame to the matching cost (the matcher's
gait and repetition costs), as a RowCost prepared once for the index (SearchIndex.row_cost:
its per-row values and per-box minima) plus a few sparse extra costs per query
(RowCost.plus, the frames played lately). The boxes add each box's minimum prepared cost to
its lower bound (still a lower bound: no row of the box costs less), and re-cost the rows they
scan with both parts; the brute scan ranks by distance plus cost. So every method returns
the row that a full scan of distance + cost returns, without an O(N) pass per query.

A query marks excluded rows and sparse costs in a buffer (the boxes: the RowCost's cost per
box position, restored after the search): one query at a time per index.
"""

import numpy as np

try:    # np.einsum is this C function behind a Python wrapper (a microsecond a call, a few per search)
    from numpy._core.multiarray import c_einsum as _einsum
except ImportError:     # pragma: no cover
    _einsum = np.einsum

SMALL_BOX_FRAMES = 16      # rows per small box
LARGE_BOX_FRAMES = 256     # rows per large box (a multiple of the small)
SEED_LARGE_BOXES = 16       # large boxes with the lowest bounds, searched first for a good best
FIRST_SCAN_BOXES = 16       # small boxes scanned for that first best; later batches grow 2x, 8x, ...
LOOSE_EXTENT_STDS = 2.0     # large-box bounds skip dims whose boxes span more (they prune nothing)
AUTO_BRUTE_MAX_ROWS = 16_000  # 'auto': brute up to this many candidate rows, boxes above (module docstring)
METHODS = ("auto", "brute", "boxes")

# A lower bound only prunes when it exceeds the best cost times this: float32 rounding of the
# bound (relative, ~1e-6 over 27 terms) can never prune the box of the true nearest row.
BOUND_SLACK = 1.0 + 1e-5
# Bound on the float32 rounding of |x|^2 - 2 x.q relative to its terms' magnitude (27 terms,
# eps 6e-8; generous): rows this close to the best are re-costed exactly.
BRUTE_RELATIVE_ERROR = 1e-5


def squared_distance(rows, query):
    """Matching cost (...,) float32 of rows (..., D) for query (D,)."""
    diff = rows - query
    return _einsum("...i,...i->...", diff, diff)


def principal_axes(rows):
    """(D, D) orthonormal basis (columns) of the principal axes of rows (N, D), float64."""
    if len(rows) < 2:
        return np.eye(rows.shape[1])
    centred = rows.astype(np.float64) - rows.mean(axis=0)
    _, vectors = np.linalg.eigh(centred.T @ centred)
    return vectors[:, ::-1]


def box_extents(rows, valid, frames):
    """Centre and half extent (B, D) float32 of the valid rows of each box of `frames` rows.

    rows (B * frames, D), valid (B * frames,) bool. The half extent is rounded up so that the
    float32 box [centre - half, centre + half] holds every valid row; a box without valid
    rows gets half = -inf, hence a lower bound of +inf.
    """
    grouped = rows.reshape(-1, frames, rows.shape[1]).astype(np.float64)
    ok = valid.reshape(-1, frames, 1)
    lo = np.where(ok, grouped, np.inf).min(axis=1)
    hi = np.where(ok, grouped, -np.inf).max(axis=1)
    empty = ~ok.any(axis=1)
    centre = np.where(empty, 0.0, 0.5 * (np.where(empty, 0.0, lo) + np.where(empty, 0.0, hi)))
    centre = centre.astype(np.float32)
    half = np.maximum(hi - centre, centre - lo) * (1.0 + 1e-6)
    half = np.where(empty, -np.inf, half).astype(np.float32)
    half = np.where(np.isfinite(half), np.nextafter(half, np.float32(np.inf)), half)
    return centre, half.astype(np.float32)


def box_lower_bound(query, centre, half, axis=-1):
    """Lower bound of squared_distance(rows, query) over each box: sum of max(|q - c| - h, 0)^2.

    query broadcasts against centre and half; the sum runs over `axis` (the feature axis).
    """
    t = np.abs(centre - query)
    t -= half
    np.maximum(t, 0.0, out=t)
    if axis in (-1, t.ndim - 1):
        return np.einsum("...i,...i->...", t, t)
    return np.einsum("i...,i...->...", t, t)


def _merged(bound, ids, more_bound, more_ids):
    """(bound, ids) and (more_bound, more_ids) together, ascending by bound."""
    bound = np.concatenate([bound, more_bound])
    order = bound.argsort()
    return bound[order], np.concatenate([ids, more_ids])[order]


def compact_ranges(frames, exclude):
    """Half-open frame ranges `exclude` ((start, stop), ...) -> the non-empty ranges
    [(lo, hi), ...] of compact rows, compact row i being frame frames[i] (frames (M,) ascending)."""
    out = []
    for start, stop in exclude:
        lo, hi = np.searchsorted(frames, (start, stop))
        if hi > lo:
            out.append((int(lo), int(hi)))
    return out


def kd_order(points, small, large):
    """Order (M,) of rows points (M, D) that makes every run of `small` consecutive rows (and
    of `large`, a multiple of small) a cell of a k-d partition: recursive splits at the median
    of the widest dimension, at multiples of `large` (then of `small`), so the cells are
    aligned with the boxes."""
    order = np.arange(len(points))
    segments = [(0, len(points))]
    while segments:
        split = []
        for a, b in segments:
            size = b - a
            if size <= small:
                continue
            unit = large if size > large else small
            units = -(-size // unit)
            m = a + unit * -(-units // 2)                   # the first half of the units, rounded up
            rows = order[a:b]
            p = points[rows]
            dim = int(np.argmax(p.max(axis=0) - p.min(axis=0)))
            order[a:b] = rows[np.argpartition(p[:, dim], m - a)]
            split += [(a, m), (m, b)]
        segments = split
    return order


class RowCost:
    """A non-negative cost per frame added to the matching cost, prepared for one index.

    Made by SearchIndex.row_cost (O(N) once); `plus` adds one sparse cost on a few frames
    (O(1) per query: the frames are only referenced). A frame costs
    float32(dense[frame] + sparse_cost) on the sparse frames, dense[frame] elsewhere.

    'boxes': the cost per box position (`scan`, the search's own layout) is a buffer that
    each search writes its sparse costs and exclusions into and restores from `pristine`
    afterwards, so a RowCost (and the RowCosts `plus` made of it) serve one search at a time.
    """

    def __init__(self, index, per_frame, compact, scan=None, small_min=None, large_min=None):
        self.index = index
        self.per_frame = per_frame          # (N,) float32 dense cost per frame
        self.compact = compact              # (M,) float32 dense cost per candidate row
        self.compact_max = float(compact.max(initial=0.0))
        # 'boxes': (P + 1,) float32 per box position (+inf on padding; the last: a scratch slot
        # that frames without a candidate row map to), its pristine copy, and the minima.
        self.scan = scan
        self.pristine = None if scan is None else scan.copy()
        self.scan_boxed = None if scan is None else scan[:-1].reshape(-1, index._small)   # (S, small) view
        self.small_min = small_min          # (L, per_large) float32 minimum per small box, or None
        self.large_min = large_min          # (L,) float32 minimum per large box, or None
        # The boxes' half extents with one more axis, -sqrt(minimum): the bound's sum of
        # squares then adds the minimum itself (SearchIndex._build_boxes).
        self.small_half = self.large_half = None
        if small_min is not None:
            root = -np.sqrt(small_min)[..., None]
            self.small_half = np.concatenate([index._small_half, root], axis=-1)   # (L, per_large, D + 1)
            self.large_half = np.concatenate([index._large_half, -np.sqrt(large_min)[None]])   # (D' + 1, L)
        self.sparse_frames = np.zeros(0, np.int64)   # (K,) frames with the sparse cost
        self.sparse_cost = np.float32(0.0)
        self.sparse_max = 0.0
        self._shared = {}                   # per dense part: 'brute_base', row norms + compact

    @property
    def sparse_costs(self):
        """(K,) float32 sparse cost of each of sparse_frames."""
        return np.full(len(self.sparse_frames), self.sparse_cost, np.float32)

    def plus(self, frames, cost):
        """This cost with `cost` (scalar >= 0) added once on each of frames (K,) (repeats count once)."""
        if len(self.sparse_frames):
            raise ValueError("plus() applies to a RowCost without sparse costs")
        out = object.__new__(RowCost)       # shares the dense part, its box minima and _shared
        out.__dict__.update(self.__dict__)
        # Unsorted, repeats kept: the searches only ever assign a frame's cost (a repeat
        # assigns the same value again), so a repeat counts once.
        out.sparse_frames = np.asarray(frames, np.int64).ravel()
        out.sparse_cost = np.float32(cost)
        out.sparse_max = float(out.sparse_cost)
        return out

    def at(self, frame):
        """The cost (float) of one frame, as the search adds it."""
        if len(self.sparse_frames) and (self.sparse_frames == frame).any():
            return float(self.per_frame[frame] + self.sparse_cost)
        return float(self.per_frame[frame])

    def dense(self):
        """(N,) float32 cost per frame, both parts (for checks and the brute reference)."""
        out = self.per_frame.copy()
        out[self.sparse_frames] = self.per_frame[self.sparse_frames] + self.sparse_cost
        return out


class SearchIndex:
    """Exact nearest-neighbour index over motion-matching features.

    features: (N, D) float32, normalised and weighted.
    candidate_mask: (N,) bool, or None for all rows; False rows are never returned.
    method: 'auto', 'brute' or 'boxes'; ``self.method`` is the one used.
    small_box_frames, large_box_frames: box sizes in rows (large a multiple of small).
    box_order: the boxes' order of the candidate rows, (points (M, D), small, large) ->
        (M,) row indices (kd_order: cells of a k-d partition).
    """

    def __init__(self, features, candidate_mask=None, method="auto",
                 small_box_frames=SMALL_BOX_FRAMES, large_box_frames=LARGE_BOX_FRAMES, box_order=kd_order):
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, not {method!r}")
        self.box_order = box_order
        if large_box_frames % small_box_frames:
            raise ValueError("large_box_frames must be a multiple of small_box_frames")
        features = np.asarray(features, dtype=np.float32)
        if features.ndim != 2:
            raise ValueError("features must be (N, D)")
        n = len(features)
        mask = np.ones(n, bool) if candidate_mask is None else np.asarray(candidate_mask, bool)
        if mask.shape != (n,):
            raise ValueError("candidate_mask must be (N,)")

        self.num_frames, self.num_features = features.shape
        # Only candidate rows are indexed; compact row i is frame self.frames[i].
        self.frames = np.flatnonzero(mask)
        self._compact_of = np.full(n, -1, np.int64)   # frame -> compact row, -1 for non-candidates
        self._compact_of[self.frames] = np.arange(len(self.frames))
        self.rows = np.ascontiguousarray(features[self.frames])
        self._row_norms = None
        self._scan_cost = None
        self._sparse_buffer = None
        if method == "auto":
            method = "brute" if len(self.frames) <= AUTO_BRUTE_MAX_ROWS else "boxes"
        self.method = method
        if method == "boxes":
            self._build_boxes(small_box_frames, large_box_frames)

    def _build_boxes(self, small_frames, large_frames):
        m, d = self.rows.shape
        padded = -(-max(m, 1) // large_frames) * large_frames
        valid = np.arange(padded) < m
        per_large = large_frames // small_frames

        # Boxes are bounded along the principal axes of the features: a rotation keeps every
        # distance, and the features are strongly correlated (feet with hips, positions with
        # velocities), so boxes aligned with them are much tighter than axis-aligned ones.
        self._basis = principal_axes(self.rows)
        pca = self.rows @ self._basis
        # One more axis, always 0 in the rotated query and the box centres: there the half
        # extent is -sqrt(the box's least row cost) (RowCost), so the bound's sum of squares
        # includes that cost, without one more operation per search.
        self._basis_ext = np.concatenate([self._basis, np.zeros((d, 1))], axis=1)   # (D, D + 1)
        # Box position i holds compact row self._order[i]: the cells of a k-d partition
        # (kd_order), or another order (box_order).
        self._order = self.box_order(pca, small_frames, large_frames)
        self._position = np.empty(m, np.int64)
        self._position[self._order] = np.arange(m)
        self._order_padded = np.concatenate([self._order, np.full(padded - m, np.iinfo(np.int64).max)])
        rows = np.zeros((padded, d), np.float32)
        rows[:m] = self.rows[self._order]
        rows_pca = np.zeros((padded, d))
        rows_pca[:m] = pca[self._order]
        # Frame -> box position; frames without a candidate row -> the scratch slot `padded`.
        self._frame_position = np.full(self.num_frames, padded, np.int64)
        self._frame_position[self.frames] = self._position

        self._small = small_frames
        self._rows_boxed = rows.reshape(-1, small_frames, d)              # (S, small, D)
        self._padded = padded
        self._zero_cost = None                                            # RowCost of zeros, made when needed

        centre, half = box_extents(rows_pca, valid, small_frames)
        centre = np.concatenate([centre, np.zeros((len(centre), 1), np.float32)], axis=1)
        self._small_centre = centre.reshape(-1, per_large, d + 1)         # (L, per_large, D + 1)
        self._small_half = half.reshape(-1, per_large, d)                 # (RowCost adds its axis)
        self._zeros = np.zeros(d + 1, np.float32)      # max(t, 0) against an array: numpy's fast loop
        self._small_ids = np.arange(len(centre)).reshape(-1, per_large)   # (L, per_large)

        centre, half = box_extents(rows_pca, valid, large_frames)
        # Dims in which large boxes span the whole range (e.g. the feet over a gait cycle)
        # add ~nothing to their bounds: leave them out of that level (still a lower bound).
        full = np.isfinite(half[:, 0])
        dims = np.arange(d)
        if m > 1 and full.any():
            spread = 2.0 * half[full].mean(axis=0) / (rows_pca[valid].std(axis=0) + 1e-12)
            tight = np.flatnonzero(spread <= LOOSE_EXTENT_STDS)
            dims = tight if len(tight) else dims
        self._large_dims = dims
        self._large_dims_ext = np.append(dims, d)      # and the cost axis
        # Transposed (D', L): the bound of all large boxes runs along contiguous memory.
        self._large_centre = np.concatenate([centre[:, self._large_dims].T, np.zeros((1, len(centre)), np.float32)])
        self._large_half = np.ascontiguousarray(half[:, self._large_dims].T)

    # -- queries -----------------------------------------------------------------------

    def row_cost(self, cost_per_frame):
        """RowCost of cost_per_frame (N,) >= 0 for this index (prepared once, O(N))."""
        per_frame = np.ascontiguousarray(cost_per_frame, dtype=np.float32).reshape(self.num_frames)
        compact = per_frame[self.frames]
        scan = small_min = large_min = None
        if self.method == "boxes":
            m = len(compact)
            scan = np.full(self._padded + 1, np.inf, np.float32)   # padding: never returned
            scan[:m] = compact[self._order]
            scan[-1] = 0.0                                           # the scratch slot
            boxed = scan[:m]
            # The minima over the candidate rows of each box (a box without any: 0).
            small_min = np.zeros(len(self._small_ids.ravel()), np.float32)
            full, rest = divmod(m, self._small)
            if full:
                small_min[:full] = boxed[:full * self._small].reshape(full, self._small).min(axis=1)
            if rest:
                small_min[full] = boxed[full * self._small:].min()
            small_min = small_min.reshape(self._small_ids.shape)
            large_min = small_min.min(axis=1)
        return RowCost(self, per_frame, compact, scan, small_min, large_min)

    def nearest(self, query, exclude=(), row_cost=None):
        """Best frame for query (D,): (frame index int, cost float), or (-1, inf).

        exclude: half-open frame ranges ((start, stop), ...) never returned.
        row_cost: optional non-negative cost per frame added to its matching cost (the
        matcher's gait and repetition costs): a RowCost of this index (row_cost(), plus()),
        or an (N,) array (prepared on the fly: O(N)).
        """
        query = np.asarray(query, dtype=np.float32).reshape(self.num_features)
        if len(self.frames) == 0:
            return -1, float("inf")
        if row_cost is not None and not isinstance(row_cost, RowCost):
            row_cost = self.row_cost(row_cost)
        if row_cost is not None and row_cost.index is not self:
            raise ValueError("row_cost was prepared for another SearchIndex")
        if self.method == "boxes":
            row, cost = self._nearest_boxes(query, exclude, row_cost)
        else:
            row, cost = self._nearest_brute(query, self._compact_ranges(exclude), row_cost)
        if row < 0 or not np.isfinite(cost):
            return -1, float("inf")
        return int(self.frames[row]), float(cost)

    def _sparse_rows(self, row_cost):
        """Compact rows (K',) of row_cost's sparse part on candidate rows, and its cost (float32)."""
        frames = row_cost.sparse_frames
        if not len(frames):
            return frames, row_cost.sparse_cost
        rows = self._compact_of[frames]
        ok = rows >= 0
        if ok.all():
            return rows, row_cost.sparse_cost
        return rows[ok], row_cost.sparse_cost

    def _compact_ranges(self, exclude):
        return compact_ranges(self.frames, exclude)

    def _nearest_brute(self, query, ranges, row_cost=None):
        # |x - q|^2 = |x|^2 - 2 x.q + |q|^2: one matrix-vector product (BLAS) ranks every row
        # (with its row cost: the dense part is folded into the norms once per RowCost);
        # the rows within its rounding error of the best are then costed exactly, so the
        # result is the same as a full exact scan.
        if self._row_norms is None:
            self._row_norms = np.einsum("ij,ij->i", self.rows, self.rows)
            self._norm_max = float(self._row_norms.max(initial=0.0))
        base, cost_max, sparse_rows, sparse_costs = self._row_norms, 0.0, (), ()
        if row_cost is not None:
            base = row_cost._shared.get("brute_base")
            if base is None:
                base = row_cost._shared["brute_base"] = self._row_norms + row_cost.compact
            sparse_rows, sparse_costs = self._sparse_rows(row_cost)
            cost_max = row_cost.compact_max + row_cost.sparse_max
        # einsum, not `rows @ query`: BLAS hands a product this size to its worker threads,
        # and waking them costs milliseconds whenever the cores are busy (the viewport,
        # another program): far more than the product.
        approx = _einsum("ij,j->i", self.rows, query)
        approx *= -2.0
        approx += base
        if len(sparse_rows):
            approx[sparse_rows] += sparse_costs
        for lo, hi in ranges:
            approx[lo:hi] = np.inf
        best = int(np.argmin(approx))
        if not np.isfinite(approx[best]):
            return -1, np.inf
        q_norm = float(np.sqrt(np.dot(query, query)))
        tolerance = BRUTE_RELATIVE_ERROR * (self._norm_max + cost_max + 2.0 * np.sqrt(self._norm_max) * q_norm + 1.0)
        close = np.flatnonzero(approx <= approx[best] + 2.0 * tolerance)
        cost = squared_distance(self.rows[close], query)
        if row_cost is not None:
            extra = row_cost.compact[close]
            if len(sparse_rows):     # the sparse part of the close rows, through a zeroed buffer
                if self._sparse_buffer is None:
                    self._sparse_buffer = np.zeros(len(self.rows), np.float32)
                self._sparse_buffer[sparse_rows] = sparse_costs
                extra = extra + self._sparse_buffer[close]
                self._sparse_buffer[sparse_rows] = 0.0
            cost = cost + extra
        i = int(np.argmin(cost))  # the first minimum: the lowest frame wins ties
        return int(close[i]), cost[i]

    # -- bounding boxes ----------------------------------------------------------------

    def _nearest_boxes(self, query, exclude, row_cost=None):
        # The cost per box position (its scan buffer) takes this search's sparse costs and
        # +inf on the excluded frames (frames without a candidate row write the scratch
        # slot), restored afterwards: the scan then reads one array.
        cost = row_cost
        if cost is None:
            if self._zero_cost is None:
                self._zero_cost = self.row_cost(np.zeros(self.num_frames, np.float32))
            cost = self._zero_cost
        scan, pristine, position = cost.scan, cost.pristine, self._frame_position
        sparse = len(cost.sparse_frames)
        touched = [position[cost.sparse_frames]] if sparse else []
        touched += [position[max(start, 0):max(stop, 0)] for start, stop in exclude]
        if not touched:
            return self._search_boxes(query, cost)
        touched = touched[0] if len(touched) == 1 else np.concatenate(touched)
        try:
            if sparse:
                where = touched[:sparse]
                scan[where] = pristine[where] + cost.sparse_cost
            scan[touched[sparse:]] = np.inf       # after the sparse costs: exclusion wins
            return self._search_boxes(query, cost)
        finally:
            scan[touched] = pristine[touched]

    def _search_boxes(self, query, cost):
        # (D + 1,): float64 rotation, as the boxes; the last axis (0) for the row costs.
        rotated = np.dot(query, self._basis_ext).astype(np.float32)
        # No row of a box costs less than the box's minimum row cost: bound + that minimum
        # is still a lower bound (the cost axis adds it). The sparse costs, >= 0, are left out.
        t = self._large_centre - rotated[self._large_dims_ext, None]
        np.abs(t, out=t)
        t -= cost.large_half
        np.maximum(t, self._zeros[:1, None], out=t)
        large_bound = _einsum("ij,ij->j", t, t)
        large_order = large_bound.argsort()
        scan = cost.scan_boxed
        # The small boxes of the most promising large boxes, by ascending bound; their first
        # FIRST_SCAN_BOXES give a first best, which prunes most other large boxes. Then in
        # growing batches until the best cost is below the next lower bound; whenever a
        # large box not yet opened could still beat the best, its small boxes join the
        # queue (it is sorted again).
        opened = min(SEED_LARGE_BOXES, len(large_order))
        bound, small = self._small_bounds(rotated, large_order[:opened], cost.small_half)
        best_cost, best_row = np.inf, -1
        start, batch = 0, FIRST_SCAN_BOXES
        while True:
            limit = best_cost * BOUND_SLACK
            if opened < len(large_order) and large_bound[large_order[opened]] <= limit and \
                    (best_row >= 0 or start >= len(small)):
                more = int(large_bound[large_order].searchsorted(limit, side="right"))
                new_bound, new_small = self._small_bounds(rotated, large_order[opened:more], cost.small_half,
                                                          sort=False)
                bound, small = _merged(bound[start:], small[start:], new_bound, new_small)
                start, opened = 0, more
            if start >= len(small) or bound[start] > limit:
                return best_row, best_cost
            stop = start + int(bound[start:start + batch].searchsorted(limit, side="right"))
            best_cost, best_row = self._scan(query, small[start:stop], scan, best_cost, best_row)
            start, batch = stop, (2 * batch if batch == FIRST_SCAN_BOXES else 4 * batch)

    def _small_bounds(self, rotated, large, small_half, sort=True):
        """Lower bounds (K * per_large,) and ids of the small boxes of large boxes (K,),
        ascending by bound when `sort`."""
        t = self._small_centre[large]                             # (K, per_large, D + 1), then in place
        t -= rotated
        np.abs(t, out=t)
        t -= small_half[large]                                    # with the cost axis (RowCost)
        np.maximum(t, self._zeros, out=t)
        bound = _einsum("...i,...i->...", t, t)
        bound, small = bound.ravel(), self._small_ids[large].ravel()
        if not sort:
            return bound, small
        order = bound.argsort()
        return bound[order], small[order]

    def _scan(self, query, small, scan, best_cost, best_row):
        """Best of the rows of small boxes `small` (K,), with their costs `scan` (S, small)
        (row cost, sparse cost, +inf where excluded), against (best_cost, best_row)."""
        diff = self._rows_boxed[small]                             # (K, small, D), as squared_distance
        diff -= query
        cost = _einsum("...i,...i->...", diff, diff)               # (K, small)
        cost += scan[small]
        i = int(cost.argmin())
        c = cost.flat[i]
        if c <= best_cost:
            # Among rows of equal cost the lowest compact row (frame) wins, whatever the box order.
            tied = cost == c
            if np.count_nonzero(tied) == 1:
                row = int(self._order_padded[int(small[i // self._small]) * self._small + i % self._small])
            else:
                tied = np.flatnonzero(tied)
                positions = small[tied // self._small] * self._small + tied % self._small
                row = int(self._order_padded[positions].min())
            if c < best_cost or row < best_row:
                return c, row
        return best_cost, best_row
