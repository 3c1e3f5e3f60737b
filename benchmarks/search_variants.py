"""The search variants production does not run, kept for the benchmarks to compare with
core.search's methods (benchmarks/bench_search.py, bench_database.py):

- 'kdtree': scipy.spatial.cKDTree over the candidate rows, the k nearest grown until a
  valid one is certain. On 27-D motion features with the current neighbourhood excluded
  it is about as fast as the boxes, so core.search's 'auto' does not pick it.
- 'boxes_time': core.search's boxes over runs of consecutive frames (Holden's layout,
  time_order) instead of the cells of a k-d partition (core.search.kd_order).

Both are exact: the same frame as the brute scan for every query (ties: the lowest frame).
"""

import numpy as np
from scipy.spatial import cKDTree

METHODS = ("brute", "boxes", "boxes_time", "kdtree", "auto")   # the benchmarks' rows


def time_order(points, small, large):
    """(M,) box order of the candidate rows points (M, D): as they come, consecutive frames."""
    return np.arange(len(points))


class KDTreeIndex:
    """Exact nearest frame by a k-d tree: SearchIndex.nearest's answers (without row costs).

    search: the add-on's core.search module; features (N, D) float32; candidate_mask (N,)
    bool or None for all rows.
    """

    method = "kdtree"

    def __init__(self, search, features, candidate_mask=None):
        features = np.asarray(features, dtype=np.float32)
        mask = np.ones(len(features), bool) if candidate_mask is None else np.asarray(candidate_mask, bool)
        self._search = search
        self.num_features = features.shape[1]
        self.frames = np.flatnonzero(mask)                   # compact row i is frame frames[i]
        self.rows = np.ascontiguousarray(features[self.frames])
        self._tree = cKDTree(self.rows.astype(np.float64)) if len(self.rows) else None

    def nearest(self, query, exclude=()):
        """Best frame for query (D,): (frame index int, cost float), or (-1, inf); exclude:
        half-open frame ranges ((start, stop), ...) never returned."""
        query = np.asarray(query, dtype=np.float32).reshape(self.num_features)
        if len(self.frames) == 0:
            return -1, float("inf")
        row, cost = self._nearest(query, self._search.compact_ranges(self.frames, exclude))
        if row < 0 or not np.isfinite(cost):
            return -1, float("inf")
        return int(self.frames[row]), float(cost)

    def _nearest(self, query, ranges, k=16):
        m = len(self.rows)
        q64 = query.astype(np.float64)
        while True:
            k = min(k, m)
            dist, rows = self._tree.query(q64, k=k)
            rows, dist = np.atleast_1d(rows), np.atleast_1d(dist)
            ok = np.ones(len(rows), bool)
            for lo, hi in ranges:
                ok &= (rows < lo) | (rows >= hi)
            if ok.any():
                cost = self._search.squared_distance(self.rows[rows[ok]], query)   # as every method costs
                c = cost.min()
                row = int(rows[ok][cost == c].min())
                # Exact once every unseen row is clearly farther (tree distances are float64,
                # our costs float32).
                if k == m or dist[-1] ** 2 > c * (1.0 + 1e-4) + 1e-12:
                    return row, c
            elif k == m:
                return -1, np.inf
            k *= 4


def make_index(search, features, mask, method):
    """An index answering nearest(query, exclude) by `method`: one of METHODS. search: the
    add-on's core.search module."""
    if method == "kdtree":
        return KDTreeIndex(search, features, mask)
    if method == "boxes_time":
        return search.SearchIndex(features, mask, method="boxes", box_order=time_order)
    return search.SearchIndex(features, mask, method=method)


def used_method(index, method):
    """The method `index` (made by make_index for `method`) runs: 'auto' resolved."""
    return "boxes_time" if method == "boxes_time" else index.method
