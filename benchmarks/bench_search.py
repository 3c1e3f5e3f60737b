"""Per-query timing of core.search: brute force vs the accelerated exact methods.

    python benchmarks/bench_search.py [--json out.json] [--sizes 10000 100000] [--queries 1000]

The database is motion-like: synthetic locomotion clips (smooth random speed and turning,
a gait phase driving periodic feet, future trajectory 20/40/60 frames ahead in the root's
frame), laid out like the matching features (27 = 2 feet x (3 position + 3 velocity) + hip
velocity 3 + trajectory positions 6 + trajectory directions 6), normalised per feature group.
Frames whose trajectory window runs past their clip's end are masked out.

Queries, like the controller's: the pose part of a random database frame with a desired
trajectory blended towards another frame's ('blend'); or a frame plus Gaussian noise of 0.3
feature standard deviations ('noisy', harder: far from the data). Each query excludes the
+-20 frames around its source frame (the current neighbourhood).
"""

import argparse
import json
import pathlib
import platform
import time

import numpy as np

from devkit.search_features import (EXCLUDE_HALF_WIDTH_FRAMES, FEATURE_GROUPS, FPS,  # noqa: F401
                                    TRAJECTORY_FRAMES, controller_queries, exhaustive,
                                    motion_like_features, normalise_groups)
from search_variants import METHODS, make_index, used_method


def time_queries(indices, queries, exclude, repeats=5):
    """Best of `repeats` mean seconds per query for each index {name: SearchIndex}, the
    methods interleaved within every repeat (fair under background load); and the results."""
    best = {m: np.inf for m in indices}
    results = {}
    for _ in range(repeats):
        for m, index in indices.items():
            t0 = time.perf_counter()
            results[m] = [index.nearest(q, e) for q, e in zip(queries, exclude)]
            best[m] = min(best[m], (time.perf_counter() - t0) / len(queries))
    return best, results


def run(search, sizes, n_queries, methods, kinds):
    """One result row per (size, query kind, method); 'brute' must be among the methods.
    search: the add-on's core.search module (addon.core.search)."""
    rows = []
    for n in sizes:
        features, mask, _ = motion_like_features(n)
        indices, build_s = {}, {}
        for m in methods:
            t0 = time.perf_counter()
            indices[m] = make_index(search, features, mask, m)
            build_s[m] = time.perf_counter() - t0
        for kind in kinds:
            queries, exclude = controller_queries(features, mask, n_queries, kind)
            timings, results = time_queries(indices, queries, exclude)
            for m in methods:
                used = used_method(indices[m], m)
                exact = all(a[0] == b[0] and abs(a[1] - b[1]) <= 1e-5
                            for a, b in zip(results[m], results["brute"]))
                rows.append(dict(
                    frames=n, candidates=int(mask.sum()), queries=kind,
                    method=m if m == used else f"{m}({used})", used=used,
                    us_per_query=timings[m] * 1e6, speedup=timings["brute"] / timings[m],
                    build_s=build_s[m], agrees_with_brute=exact))
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", help="write the results to this file")
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000])
    parser.add_argument("--queries", type=int, default=1000)
    parser.add_argument("--methods", nargs="+", default=list(METHODS))
    parser.add_argument("--kinds", nargs="+", default=["blend", "noisy"])
    args = parser.parse_args(argv)
    methods = ["brute"] + [m for m in args.methods if m != "brute"]
    from devkit import harness   # the add-on's core.search, as loaded in Blender (the only copy of core)
    rows = run(harness.load_addon().core.search, args.sizes, args.queries, methods, args.kinds)
    print(f"{'frames':>8} {'queries':>8} {'method':>12} {'us/query':>10} {'speed-up':>9} {'build s':>8} exact")
    for r in rows:
        print(f"{r['frames']:>8} {r['queries']:>8} {r['method']:>12} {r['us_per_query']:>10.1f} "
              f"{r['speedup']:>8.1f}x {r['build_s']:>8.3f} {r['agrees_with_brute']}")
    if args.json:
        meta = dict(python=platform.python_version(), numpy=np.__version__,
                    machine=platform.machine(), processor=platform.processor())
        pathlib.Path(args.json).write_text(json.dumps(dict(meta=meta, results=rows), indent=2))
    return rows


if __name__ == "__main__":
    main()
