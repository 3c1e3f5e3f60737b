import numpy as np
import pytest

from devkit.search_features import controller_queries, exhaustive, motion_like_features
from core import search


@pytest.fixture(scope="module")
def db20k():
    features, mask, _ = motion_like_features(20_000, seed=3)
    rng = np.random.default_rng(4)
    mask &= rng.random(len(mask)) > 0.1          # and some random holes
    return features, mask


def random_exclusions(n_frames, sources, rng):
    """Per query: the +-20 frames around its source and 0-2 random ranges."""
    out = []
    for s in sources:
        ranges = [(int(s) - 20, int(s) + 21)]
        for _ in range(rng.integers(0, 3)):
            start = int(rng.integers(-50, n_frames))
            ranges.append((start, start + int(rng.integers(0, 400))))
        out.append(tuple(ranges))
    return out


def reference(features, mask, query, exclude):
    """Plain float64 numpy: (lowest best frame, cost) over allowed frames, or (-1, inf)."""
    allowed = mask.copy()
    for start, stop in exclude:
        allowed[max(start, 0):max(stop, 0)] = False
    if not allowed.any():
        return -1, np.inf
    cost = np.sum((features.astype(np.float64) - query) ** 2, axis=1)
    cost[~allowed] = np.inf
    i = int(np.argmin(cost))
    return i, cost[i]


def assert_agree(a, b, features, mask, queries, exclude):
    for q, e in zip(queries, exclude):
        (i, ci), (j, cj) = a.nearest(q, e), b.nearest(q, e)
        assert i == j, (i, j, ci, cj)
        assert abs(ci - cj) <= 1e-5
        allowed = mask[i] and not any(s <= i < t for s, t in e)
        assert allowed


@pytest.mark.parametrize("method", ["brute", "boxes", "auto"])
def test_query_equal_to_a_row_returns_that_row(db20k, method):
    features, mask = db20k
    index = search.SearchIndex(features, mask, method=method)
    for i in np.flatnonzero(mask)[::997]:
        frame, cost = index.nearest(features[i])
        assert frame == i and cost == 0.0


def test_brute_agrees_with_plain_numpy(db20k):
    features, mask = db20k
    brute = search.SearchIndex(features, mask, method="brute")
    rng = np.random.default_rng(5)
    queries, _ = controller_queries(features, mask, 200, "noisy")
    exclude = random_exclusions(len(features), rng.integers(0, len(features), 200), rng)
    for q, e in zip(queries, exclude):
        i, c = brute.nearest(q, e)
        j, d = reference(features, mask, q, e)
        assert abs(c - d) <= 1e-4 * max(d, 1.0)
        assert i == j or abs(np.sum((features[i] - q) ** 2) - d) <= 1e-4 * max(d, 1.0)


def consecutive_frames(points, small, large):
    """Box order of Holden's layout: runs of consecutive frames."""
    return np.arange(len(points))


@pytest.mark.parametrize("n_frames, box_order", [(20_000, search.kd_order), (100_000, search.kd_order),
                                                 (20_000, consecutive_frames)])
def test_boxes_and_brute_agree_on_motion_like_data(n_frames, box_order):
    features, mask, _ = motion_like_features(n_frames, seed=n_frames)
    rng = np.random.default_rng(n_frames + 1)
    mask &= rng.random(n_frames) > 0.05
    brute = search.SearchIndex(features, mask, method="brute")
    boxes = search.SearchIndex(features, mask, method="boxes", box_order=box_order)
    assert boxes.method == "boxes"
    blend, src_b = controller_queries(features, mask, 500, "blend", seed=7)
    noisy, src_n = controller_queries(features, mask, 300, "noisy", seed=8)
    far = rng.normal(scale=2.0, size=(200, features.shape[1])).astype(np.float32)
    queries = np.concatenate([blend, noisy, far])
    sources = [e[0][0] + 20 for e in src_b + src_n] + list(rng.integers(0, n_frames, 200))
    exclude = random_exclusions(n_frames, sources, rng)
    assert_agree(brute, boxes, features, mask, queries, exclude)


def test_auto_picks_brute_for_small_and_boxes_for_large_databases(db20k):
    features, mask = db20k
    assert search.SearchIndex(features[:1000], mask[:1000]).method == "brute"
    assert search.SearchIndex(features[:10_000], mask[:10_000]).method == "brute"
    assert mask.sum() > search.AUTO_BRUTE_MAX_ROWS
    assert search.SearchIndex(features, mask).method == "boxes"      # 20,000 frames


@pytest.mark.parametrize("method", ["brute", "boxes"])
def test_exclusions_and_mask_are_honoured(db20k, method):
    features, mask = db20k
    index = search.SearchIndex(features, mask, method=method)
    rng = np.random.default_rng(11)
    masked = np.flatnonzero(~mask)[::50]
    for i in masked:   # a masked row is never returned, even for its own features
        frame, _ = index.nearest(features[i])
        assert frame != i and mask[frame]
    for i in np.flatnonzero(mask)[::1000]:
        q = features[i] + rng.normal(scale=0.01, size=features.shape[1]).astype(np.float32)
        assert index.nearest(q)[0] == reference(features, mask, q, ())[0]
        e = ((i - 30, i + 30), (0, 100))
        frame, cost = index.nearest(q, e)
        assert not (i - 30 <= frame < i + 30) and frame >= 100 and mask[frame]
        assert (frame, pytest.approx(cost, rel=1e-5, abs=1e-6)) == reference(features, mask, q, e)


@pytest.mark.parametrize("method", ["brute", "boxes"])
def test_ties_go_to_the_lowest_frame(method):
    features, _, _ = motion_like_features(6_000, seed=12)
    features[3000:4000] = features[1000:2000]    # a duplicated take
    mask = np.ones(len(features), bool)
    index = search.SearchIndex(features, mask, method=method)
    for i in (1000, 1234, 1999):
        assert index.nearest(features[i]) == (i, 0.0)
        assert index.nearest(features[i], ((i, i + 1),))[0] == i + 2000
        assert index.nearest(features[i], ((i - 10, i + 10),))[0] == i + 2000


@pytest.mark.parametrize("method", ["brute", "boxes"])
def test_nothing_available_returns_minus_one(method, db20k):
    features, mask = db20k
    q = features[10]
    none = search.SearchIndex(features, np.zeros(len(features), bool), method=method)
    assert none.nearest(q) == (-1, float("inf"))
    index = search.SearchIndex(features, mask, method=method)
    assert index.nearest(q, ((0, len(features)),)) == (-1, float("inf"))
    assert index.nearest(q, ((-5, 12_000), (11_000, len(features) + 5))) == (-1, float("inf"))
    empty = search.SearchIndex(np.zeros((0, 27), np.float32), np.zeros(0, bool), method=method)
    assert empty.nearest(q) == (-1, float("inf"))
    # A single allowed frame is found whatever its cost.
    only = np.zeros(len(features), bool)
    only[12_345] = True
    assert search.SearchIndex(features, only, method=method).nearest(q + 100.0)[0] == 12_345


def test_costs_are_bit_identical_whatever_the_batch_shape():
    rng = np.random.default_rng(13)
    rows = (rng.normal(size=(4096, 27)) * rng.uniform(0.01, 50.0, 27)).astype(np.float32)
    q = rng.normal(size=27).astype(np.float32)
    full = search.squared_distance(rows, q)
    boxed = rows.reshape(-1, 16, 27)
    for k in (1, 2, 7, 64):
        pick = rng.choice(len(boxed), k, replace=False)
        np.testing.assert_array_equal(search.squared_distance(boxed[pick], q), full.reshape(-1, 16)[pick])
    assert search.squared_distance(rows[17], q) == full[17]


def test_kd_order_makes_aligned_cells():
    rng = np.random.default_rng(16)
    points = rng.normal(size=(1000, 5))
    order = search.kd_order(points, 16, 64)
    assert sorted(order) == list(range(1000))
    # Every run of 64 (then 16) rows is split off from the rest along one dimension: cells
    # are compact, so their extents are far smaller than the data's.
    cells = points[order[:960]].reshape(-1, 16, 5)
    assert np.mean(np.ptp(cells, axis=1)) < 0.5 * np.mean(np.ptp(points, axis=0))


def test_box_lower_bounds_never_exceed_costs():
    rng = np.random.default_rng(14)
    features, mask, _ = motion_like_features(4096, seed=15)
    centre, half = search.box_extents(features, mask, 16)
    q = features[100] + rng.normal(scale=0.5, size=27).astype(np.float32)
    cost = np.where(mask, search.squared_distance(features, q), np.inf).reshape(-1, 16).min(axis=1)
    bound = search.box_lower_bound(q, centre, half)
    assert np.all(bound <= cost * search.BOUND_SLACK)
    assert np.all(np.isinf(bound[np.isinf(cost)]))


# -- row costs (the matcher's gait and repetition costs) --------------------------------

def gait_like_cost(starts, n_frames, rng, cost=4.0, share=0.4):
    """(N,) float32: `cost` on every frame of a random `share` of the clips (another gait)."""
    clip = np.searchsorted(starts, np.arange(n_frames), side="right") - 1
    return (cost * (rng.random(len(starts)) < share)[clip]).astype(np.float32)


def recently_played(source, n_frames, rng, count=250):
    """Frames the matcher played lately: mostly just before the source frame, some elsewhere."""
    near = source - rng.integers(0, 300, count)
    far = rng.integers(0, n_frames, count // 10)
    return np.clip(np.concatenate([near, far]), 0, n_frames - 1)


@pytest.mark.parametrize("n_frames", [20_000, 100_000])
def test_row_costs_give_the_exhaustive_best_for_every_method(n_frames):
    features, mask, starts = motion_like_features(n_frames, seed=n_frames + 2)
    rng = np.random.default_rng(n_frames + 3)
    mask &= rng.random(n_frames) > 0.05
    gait_cost = gait_like_cost(starts, n_frames, rng)
    indices = [search.SearchIndex(features, mask, method=m) for m in ("brute", "boxes")]
    assert [i.method for i in indices] == ["brute", "boxes"]
    prepared = [i.row_cost(gait_cost) for i in indices]
    blend, src_b = controller_queries(features, mask, 200, "blend", seed=n_frames + 4)
    noisy, src_n = controller_queries(features, mask, 100, "noisy", seed=n_frames + 5)
    queries = np.concatenate([blend, noisy])
    sources = [e[0][0] + 20 for e in src_b + src_n]
    exclude = random_exclusions(n_frames, sources, rng)
    for k, (q, e, s) in enumerate(zip(queries, exclude, sources)):
        played = recently_played(s, n_frames, rng) if k % 4 else np.zeros(0, int)
        costs = [p.plus(played, 0.4) for p in prepared]
        want = exhaustive(search, features, mask, q, e, costs[0].dense())
        for index, cost in zip(indices, costs):
            assert index.nearest(q, e, cost) == want, (index.method, k)
        if k % 10 == 0:   # a plain (N,) array: prepared on the fly, the same result
            assert indices[1].nearest(q, e, costs[0].dense()) == want


@pytest.mark.parametrize("method", ["brute", "boxes"])
def test_arbitrary_dense_row_costs_give_the_exhaustive_best(db20k, method):
    features, mask = db20k
    rng = np.random.default_rng(21)
    index = search.SearchIndex(features, mask, method=method)
    queries, ex = controller_queries(features, mask, 100, "blend", seed=22)
    for scale in (0.1, 3.0, 100.0):
        cost = (scale * rng.random(len(features)) ** 4).astype(np.float32)
        prepared = index.row_cost(cost)
        for q, e in zip(queries, ex):
            assert index.nearest(q, e, prepared) == exhaustive(search, features, mask, q, e, cost)


def test_row_cost_parts_and_checks(db20k):
    features, mask = db20k
    index = search.SearchIndex(features, mask, method="boxes")
    dense = np.zeros(len(features), np.float32)
    dense[5:9] = 4.0
    masked = np.flatnonzero(~mask[200:])[0] + 200
    cost = index.row_cost(dense).plus([7, 7, 3, masked], 0.4)    # repeats count once; a masked frame
    assert cost.at(7) == float(np.float32(4.0) + np.float32(0.4)) and cost.at(3) == float(np.float32(0.4))
    assert cost.at(5) == 4.0 and cost.at(100) == 0.0
    np.testing.assert_array_equal(np.flatnonzero(cost.dense()), [3, 5, 6, 7, 8, masked])
    with pytest.raises(ValueError):
        cost.plus([1], 0.4)                                  # one sparse part per query
    other = search.SearchIndex(features, mask, method="boxes")
    with pytest.raises(ValueError):
        other.nearest(features[0], (), cost)                 # prepared for another index
    # Everything costly: the cost changes nothing but the cost.
    i, c = index.nearest(features[100])
    flat = index.row_cost(np.full(len(features), 2.0, np.float32))
    assert index.nearest(features[100], (), flat) == (i, float(np.float32(c) + np.float32(2.0)))


def test_the_matchers_searches_are_exhaustive_bests():
    """Every search of a bake (its query, exclusions, gait and repetition costs) as the
    matcher makes it: 'boxes' and 'brute' return the exhaustive best, on the synthetic
    database of test_matching."""
    from core import matching
    import test_matching
    db = test_matching.database.build(
        [test_matching.walking_clip(test_matching.leg_rig(), f"walk_{k}", speed, turn) for k, (speed, turn) in
         enumerate([(1.3, 0.0), (1.3, 0.5), (1.0, 0.0), (2.4, 0.0), (2.4, 0.4)])], test_matching.FPS, mirror=True)
    features = db.normalised_features

    class Checked:
        """The index under test; every query is also answered by the other method and exhaustively."""

        def __init__(self, method, other):
            self.index = search.SearchIndex(features, db.candidate, method=method)
            self.other = search.SearchIndex(features, db.candidate, method=other)
            self.count, self.costed = 0, 0
            self._prepared = {}

        def row_cost(self, cost):
            prepared = self.index.row_cost(cost)
            self._prepared[id(prepared.per_frame)] = self.other.row_cost(cost)
            return prepared

        def nearest(self, query, exclude=(), cost=None):
            got = self.index.nearest(query, exclude, cost)
            dense = cost.dense()
            other = self._prepared[id(cost.per_frame)]
            other = other.plus(cost.sparse_frames, cost.sparse_costs[0]) if len(cost.sparse_frames) else other
            assert got == self.other.nearest(query, exclude, other) == \
                exhaustive(search, features, db.candidate, query, exclude, dense)
            self.count += 1
            self.costed += bool(dense.any())
            return got

    for method, other in (("boxes", "brute"), ("brute", "boxes")):
        checked = Checked(method, other)
        for speed in (1.3, 2.6):
            x = np.linspace(0.0, 12.0, 241)
            p = test_matching.path.with_arrival(test_matching.path.path_from_points(
                np.stack([x, np.sin(x / 2), 0 * x], 1), None, 'CONSTANT', speed))
            matching.simulate(db, checked, p, np.zeros(2), 0.0)
        assert checked.count > 100 and checked.costed > 50


def test_a_search_leaves_its_row_cost_as_it_was(db20k):
    """The boxes write a search's sparse costs and exclusions into the RowCost's buffer and
    restore it: an exclusion wins over a sparse cost on the same frame, frames without a
    candidate row (masked, the scratch slot) are harmless, and the next search sees only
    its own parts."""
    features, mask = db20k
    index = search.SearchIndex(features, mask, method="boxes")
    rng = np.random.default_rng(31)
    dense = (rng.random(len(features)) < 0.3).astype(np.float32) * 2.0
    base = index.row_cost(dense)
    masked = np.flatnonzero(~mask)[:20]
    for k, i in enumerate(np.flatnonzero(mask)[::2011]):
        q = features[i] + rng.normal(scale=0.05, size=features.shape[1]).astype(np.float32)
        played = np.concatenate([np.arange(i - 40, i + 40) % len(features), masked])
        exclude = ((i - 5, i + 5), (int(masked[0]), int(masked[0]) + 3), (-10, 3))
        cost = base.plus(played, 0.5) if k % 2 else base
        want = exhaustive(search, features, mask, q, exclude, cost.dense())
        assert index.nearest(q, exclude, cost) == want
        np.testing.assert_array_equal(base.scan, base.pristine)
        assert index.nearest(q, (), base) == exhaustive(search, features, mask, q, (), dense)
