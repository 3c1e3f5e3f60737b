"""Database build time and search time per query on the bundled clips (and at 100,000
frames, bench_search's synthetic motion-like database).

Used by run_all.py (which has imported the clips and built the database once); runs on
its own too:

    python benchmarks/bench_database.py [--json out.json]

Build: BVH parsing is excluded (the clips are imported first). The operator is timed with
the in-memory store cleared and a fresh cache directory, so that it really builds (it
reads each armature's F-curves into arrays, builds and writes the .npz cache); the core
build alone (`core.database.build` on `bridge.armature.read_clip` data) is timed apart,
and the operator loading the database from its cache for comparison.

Search: the real database's normalised features and candidate mask, with three query
sets: the queries the bake suite actually made (when given), and bench_search's
controller-like 'blend' and 'noisy' queries, each excluding the +-20 frames around its
source frame. Brute force against the accelerated exact methods, interleaved repeats,
best of 5 (bench_search.time_queries).
"""

import argparse
import json
import pathlib
import statistics
import tempfile
import time

BENCH_DIR = pathlib.Path(__file__).resolve().parent

import numpy as np  # noqa: E402

import bench_search  # noqa: E402
import search_variants  # noqa: E402

SEARCH_METHODS = search_variants.METHODS


def _settings_args(addon, settings):
    properties = addon.properties
    return (settings.database_fps, settings.use_mirror, properties.feature_weights(settings),
            dict(addon.bridge.request.bone_map(settings)))


def database_armatures(addon, scene):
    """The armatures of the database collection (what Build Database reads with nothing selected)."""
    coll = scene.motion_matching.source_collection or addon.bridge.mocap.database_collection(scene, create=False)
    return sorted((ob for ob in (coll.all_objects if coll else []) if ob.type == 'ARMATURE'), key=lambda ob: ob.name)


def time_build(addon, repeats=3):
    """Build timings (dict) of the clips in the scene's database collection."""
    import bpy
    context = bpy.context
    scene = context.scene
    settings = scene.motion_matching
    prefs = context.preferences.addons[addon.__name__].preferences
    saved_cache = prefs.cache_directory
    bpy.ops.object.select_all(action='DESELECT')
    obs = database_armatures(addon, scene)
    out = {"clips": len(obs), "operator_s": [], "operator_cached_s": [], "read_clips_s": [], "core_build_s": []}
    try:
        for _ in range(repeats):
            prefs.cache_directory = tempfile.mkdtemp(prefix="pmm_bench_cache_")
            addon.bridge.store.clear()
            t0 = time.perf_counter()
            result = bpy.ops.motion_matching.build_database()
            out["operator_s"].append(time.perf_counter() - t0)
            if result != {'FINISHED'}:
                raise RuntimeError(f"build_database returned {result}")
            # The same again, now loaded from the cache file just written.
            addon.bridge.store.clear()
            t0 = time.perf_counter()
            bpy.ops.motion_matching.build_database()
            out["operator_cached_s"].append(time.perf_counter() - t0)
        for _ in range(repeats):
            t0 = time.perf_counter()
            clips = [addon.bridge.armature.read_clip(ob, scene) for ob in obs]
            t1 = time.perf_counter()
            db = addon.core.database.build(clips, *_settings_args(addon, settings))
            t2 = time.perf_counter()
            out["read_clips_s"].append(t1 - t0)
            out["core_build_s"].append(t2 - t1)
    finally:
        prefs.cache_directory = saved_cache
    db = addon.bridge.store.get(settings.database_key)
    out.update(frames=db.frame_count, candidates=db.candidate_count, database_fps=db.fps,
               mirrored=bool(np.any(db.clip_mirrored)), source_clips=int(np.count_nonzero(~db.clip_mirrored)),
               nbytes=int(db.nbytes), source_frames=int(sum(len(c.rotations) for c in clips)))
    for k in ("operator_s", "operator_cached_s", "read_clips_s", "core_build_s"):
        out[k + "_best"] = min(out[k])
        out[k + "_median"] = statistics.median(out[k])
    return out


def _rows(search, features, mask, queries, exclude, label, methods, repeats):
    indices, build_s = {}, {}
    for m in methods:
        t0 = time.perf_counter()
        indices[m] = search_variants.make_index(search, features, mask, m)
        build_s[m] = time.perf_counter() - t0
    timings, results = bench_search.time_queries(indices, queries, exclude, repeats)
    rows = []
    for m in methods:
        used = search_variants.used_method(indices[m], m)
        exact = all(a[0] == b[0] for a, b in zip(results[m], results["brute"]))
        rows.append(dict(frames=len(features), candidates=int(mask.sum()), queries=label, count=len(queries),
                         method=m if m == used else f"{m}({used})", used=used, us_per_query=timings[m] * 1e6,
                         speedup=timings["brute"] / timings[m], build_s=build_s[m], agrees_with_brute=exact))
    return rows


def time_search_bundled(addon, db, recorded=None, n_queries=1000, repeats=5, methods=SEARCH_METHODS):
    """Rows (list of dict) of per-query timings on the real database (the add-on's core.search);
    recorded: (query, exclude ranges) pairs, the bakes' BakeResult.simulation.queries."""
    search = addon.core.search
    features = np.ascontiguousarray(db.normalised_features)
    mask = np.asarray(db.candidate, dtype=bool)
    methods = ["brute"] + [m for m in methods if m != "brute"]
    rows = []
    if recorded:
        queries = np.array([q for q, _ in recorded], dtype=np.float32)
        exclude = [tuple(tuple(int(v) for v in r) for r in e) for _, e in recorded]
        rows += _rows(search, features, mask, queries, exclude, "bake", methods, repeats)
    for kind in ("blend", "noisy"):
        queries, exclude = bench_search.controller_queries(features, mask, n_queries, kind)
        rows += _rows(search, features, mask, queries, exclude, kind, methods, repeats)
    return rows


def time_search_synthetic(addon, size=100_000, n_queries=300, methods=SEARCH_METHODS, kinds=("blend", "noisy")):
    """bench_search's synthetic database at `size` frames (the add-on's core.search)."""
    methods = ["brute"] + [m for m in methods if m != "brute"]
    rows = bench_search.run(addon.core.search, [size], n_queries, methods, list(kinds))
    for r in rows:
        r["count"] = n_queries
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="write the results to this file")
    args = parser.parse_args(argv)
    from devkit import harness
    addon = harness.load_addon()
    harness.import_database_scene()
    build = time_build(addon)
    db = harness.database(addon)
    rows = time_search_bundled(addon, db) + time_search_synthetic(addon)
    print(f"build: operator {build['operator_s_best']:.2f} s, core {build['core_build_s_best']:.2f} s, "
          f"reading F-curves {build['read_clips_s_best']:.2f} s, from cache {build['operator_cached_s_best']:.2f} s")
    for r in rows:
        print(f"{r['frames']:>8} {r['queries']:>6} {r['method']:>12} {r['us_per_query']:>9.1f} us "
              f"{r['speedup']:>6.1f}x exact={r['agrees_with_brute']}")
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(dict(build=build, search=rows), indent=2))


if __name__ == "__main__":
    main()
