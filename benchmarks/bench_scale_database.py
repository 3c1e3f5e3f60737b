"""Cost against database size (issue 16, "Scale"): the bundled ACCAD clips tiled, every copy
jittered, to about 10k, 50k and 100k database frames (one hour of motion is about 100k
frames at 30 Hz with mirrors). Per size: the core build (seconds, peak memory), the cache
load, the search per query with the bake's own searches (queries, exclusions, gait and
repetition row costs) by the index the bake uses ('auto') against brute force, exact
agreement checked on every query, and the bake ms per frame on that database.

Used by run_all.py; runs on its own too:

    python benchmarks/bench_scale_database.py [--sizes 10000 50000 100000] [--json out.json] [--plot scale.png]

The clips are read from the scene's armatures once (bridge.armature.read_clip; BVH import and
F-curve reading are not counted). Each size is built in a fresh Python process (core only,
no Blender) so that its peak memory (ru_maxrss, the whole process) and its timings are its
own; that process also saves and reloads the .npz cache and runs and times the searches of
core.matching.simulate along a few suite paths (TANGENT facing). The bakes then run in
Blender on that cached database (BakeJob, keys written, the action removed again).
Timings are wall clock (and CPU) on a shared machine: noisy.
"""

import argparse
import dataclasses
import json
import os
import pathlib
import pickle
import resource
import shutil
import subprocess
import sys
import tempfile
import time

BENCH_DIR = pathlib.Path(__file__).resolve().parent
REPO_DIR = BENCH_DIR.parent

import numpy as np  # noqa: E402

from devkit import path_suite  # noqa: E402

SIZES = (10_000, 50_000, 100_000)     # database frames (with mirrors)
JITTER_DEG = 2.0                      # each copy: every bone turned by a constant rotation up to this
TEMPO = 0.05                          # and played up to this much faster or slower
SEARCH_PATHS = ("figure8", "zigzag", "run_20m", "circle_r4", "slow_then_fast")
BAKE_PATHS = ("figure8", "zigzag")
MODES = ("TANGENT", "PACE")
SEARCH_REPEATS = 3                    # interleaved repeats of every search set; the best counts
GOALS = dict(build_s=15.0, peak_mb=2048.0, load_s=1.0, search_us=100.0, speedup=5.0, bake_ms=2.0)


# ---------------------------------------------------------------------------------------
# The worker: one database size, in its own process (core only)

def jittered(core, clip, copy, rng):
    """A copy of ClipData `clip`: every bone but the root turned by a constant random rotation
    of up to JITTER_DEG, the clip played up to TEMPO faster or slower (another take)."""
    bones = clip.rotations.shape[1]
    axis = rng.normal(size=(bones, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    offset = core.quat.from_scaled_angle_axis(axis * np.radians(JITTER_DEG) * rng.uniform(0.0, 1.0, (bones, 1)))
    offset[0] = (1.0, 0.0, 0.0, 0.0)
    return dataclasses.replace(clip, name=f"{clip.name}.{copy:03d}",
                               fps=clip.fps * rng.uniform(1.0 - TEMPO, 1.0 + TEMPO),
                               rotations=core.quat.mul(clip.rotations, offset[None]))


def tiled(core, clips, frames, fps, mirror, seed=0):
    """The clips, then jittered copies of them clip by clip until about `frames` database
    rows (resampled to fps, mirrored when `mirror`)."""
    rng = np.random.default_rng(seed)
    per = lambda c: (int(c.duration_s * fps) + 1) * (2 if mirror else 1)   # noqa: E731
    out, total, copy = [], 0, 0
    while total < frames:
        for clip in clips:
            if total >= frames:
                break
            out.append(clip if copy == 0 else jittered(core, clip, copy, rng))
            total += per(clip)
        copy += 1
    return out


def recorded_searches(core, db, index, names=SEARCH_PATHS):
    """Every search core.matching.simulate makes along the suite paths `names`: a list of
    (query, exclude, RowCost) and the number of simulated frames."""
    calls, frames = [], 0

    class Recording:
        def row_cost(self, cost):
            return index.row_cost(cost)

        def nearest(self, query, exclude=(), row_cost=None):
            calls.append((np.array(query), exclude, row_cost))
            return index.nearest(query, exclude, row_cost)

    for name in names:
        points, times = path_suite.SUITE[name]()
        path = core.path.with_arrival(core.path.path_from_points(points, times))
        sim = core.matching.simulate(db, Recording(), path, np.zeros(2), 0.0)
        frames += len(sim.rows)
    return calls, frames


def for_index(index, calls):
    """The recorded searches as (query, exclude, dense RowCost prepared for `index` (each
    dense part once), sparse frames, sparse cost): the sparse part is added per search, in
    the timing, as the matcher does (RowCost.plus)."""
    prepared, out = {}, []
    for query, exclude, cost in calls:
        base = prepared.get(id(cost.per_frame))
        if base is None:
            base = prepared[id(cost.per_frame)] = index.row_cost(cost.per_frame)
        out.append((query, exclude, base, cost.sparse_frames, cost.sparse_max))
    return out


def search(index, query, exclude, base, sparse_frames, sparse_cost):
    """One search as the matcher makes it: its repetition cost added to the prepared dense
    cost (RowCost.plus), then the index's nearest."""
    cost = base.plus(sparse_frames, sparse_cost) if len(sparse_frames) else base
    return index.nearest(query, exclude, cost)


def time_searches(indices, calls, repeats=SEARCH_REPEATS):
    """({name: mean wall seconds}, {name: mean CPU seconds}, {name: results}) per search for
    each index {name: SearchIndex}, the matcher's per-search RowCost.plus included: the mean
    over the searches of each search's best of `repeats`, the methods interleaved within
    every repeat (on a shared machine a process descheduled by the others makes single
    searches slow; the best of each filters much of that out, the CPU time, BLAS on one
    thread, the rest)."""
    args = {m: for_index(index, calls) for m, index in indices.items()}
    wall = {m: np.full(len(calls), np.inf) for m in indices}
    cpu = {m: np.full(len(calls), np.inf) for m in indices}
    results = {}
    clock, cpu_clock = time.perf_counter, time.process_time
    for _ in range(repeats):
        for m, index in indices.items():
            out, w, c = [], wall[m], cpu[m]
            for k, a in enumerate(args[m]):
                started, cpu_started = clock(), cpu_clock()
                out.append(search(index, *a))
                c[k] = min(c[k], cpu_clock() - cpu_started)
                w[k] = min(w[k], clock() - started)
            results[m] = out
    mean = lambda d: {m: float(np.mean(v)) if len(v) else 0.0 for m, v in d.items()}   # noqa: E731
    return mean(wall), mean(cpu), results


def worker(clips_file, frames, cache_dir):
    """One size: build, cache save and load, search timings. Returns a dict (JSON-able)."""
    import core.clip
    import core.database
    import core.database_cache
    import core.matching
    import core.path
    import core.quat
    import core.search
    import core.skeleton
    core = sys.modules["core"]
    data = pickle.loads(pathlib.Path(clips_file).read_bytes())
    fps, mirror, weights, roles = data["args"]
    clips = tiled(core, [_clip(core, c) for c in data["clips"]], frames, fps, mirror)
    rss_before_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    wall, cpu = time.perf_counter(), time.process_time()
    db = core.database.build(clips, fps, mirror, weights, roles)
    build_s, build_cpu_s = time.perf_counter() - wall, time.process_time() - cpu
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    db.key = f"scale{db.frame_count}"
    path = core.database_cache.cache_path(cache_dir, db.key)
    started = time.perf_counter()
    core.database_cache.save(db, path)
    save_s = time.perf_counter() - started
    loads = []
    for _ in range(3):   # the first just after writing; the best of three (the page cache warm)
        wall, cpu = time.perf_counter(), time.process_time()
        loaded = core.database_cache.load(path, db.key)
        loads.append((time.perf_counter() - wall, time.process_time() - cpu))
        if loaded is None:
            raise RuntimeError(f"the cache {path} did not load back")
    load_s, load_cpu_s = min(loads)

    features = db.normalised_features
    started = time.perf_counter()
    auto = core.search.SearchIndex(features, db.candidate)
    index_s = time.perf_counter() - started
    indices = dict(auto=auto, brute=core.search.SearchIndex(features, db.candidate, method="brute"))
    if auto.method != "boxes":
        indices["boxes"] = core.search.SearchIndex(features, db.candidate, method="boxes")
    calls, sim_frames = recorded_searches(core, db, auto)
    seconds, cpu_seconds, results = time_searches(indices, calls)
    exact = {m: results[m] == results["brute"] for m in indices}
    costed = sum(bool(c is not None and (c.compact_max > 0 or len(c.sparse_frames))) for _, _, c in calls)
    return dict(frames=db.frame_count, candidates=db.candidate_count, clips=len(clips),
                source_frames=int(sum(len(c.rotations) for c in clips)), build_s=build_s, build_cpu_s=build_cpu_s,
                peak_mb=peak_mb, rss_before_build_mb=rss_before_mb, nbytes_mb=db.nbytes / 2 ** 20,
                cache_mb=pathlib.Path(path).stat().st_size / 2 ** 20, save_s=save_s, load_s=load_s,
                load_cpu_s=load_cpu_s, load_first_s=loads[0][0],
                index_s=index_s, method=auto.method, searches=len(calls), searches_with_costs=costed,
                search_frames=sim_frames, us_per_search={m: s * 1e6 for m, s in seconds.items()},
                cpu_us_per_search={m: s * 1e6 for m, s in cpu_seconds.items()},
                speedup=seconds["brute"] / seconds["auto"], cpu_speedup=cpu_seconds["brute"] / cpu_seconds["auto"], exact=exact, key=db.key, cache_path=str(path))


def build_size(clips_file, frames, cache_dir, log=print):
    """Run `worker` for one size in a fresh Python process; its dict."""
    out = pathlib.Path(cache_dir) / f"scale_{frames}.json"
    code = ("import json; from benchmarks import bench_scale_database as b; "
            f"r = b.worker({str(clips_file)!r}, {int(frames)}, {str(cache_dir)!r}); "
            f"open({str(out)!r}, 'w').write(json.dumps(r))")
    # BLAS on one thread: the brute scan's CPU time is its work (two threads on a shared
    # machine are not faster), and the process's CPU time is the build's.
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    if done.returncode != 0:
        raise RuntimeError(f"the {frames}-frame worker failed: {done.stderr.strip()[-2000:]}")
    return json.loads(out.read_text())


# ---------------------------------------------------------------------------------------
# In Blender: the clips, the bakes

def bake_ms_per_frame(addon, target, db_key, mode, names=BAKE_PATHS, repeats=2):
    """Best-of-`repeats` (by CPU time) ms per simulated frame, wall and CPU, over the bakes of
    suite paths `names` with facing `mode` on the database `db_key`; keys written, each new
    action removed again."""
    import bpy
    from devkit import harness
    scene = bpy.context.scene
    position, heading = harness.character_start(addon, target)
    wall = cpu = frames = 0
    stages = {}
    for name in names:
        points, times = path_suite.SUITE[name]()
        harness.make_path(addon, path_suite.place(points, position, heading), times, name="Scale Database Path")
        best = None
        for _ in range(repeats):
            ad = target.animation_data
            action, slot = (ad.action, ad.action_slot) if ad else (None, None)
            request = addon.bridge.request.from_scene(scene, addon.preferences.usable_cache_directory()[0],
                                                      target=target, facing=mode, database_key=db_key)
            w, c = time.perf_counter(), time.process_time()
            result = addon.bridge.bake.bake(request)
            w, c = time.perf_counter() - w, time.process_time() - c
            if result.action is not None:
                bpy.data.actions.remove(result.action)
                target.animation_data.action = action
                if slot is not None:
                    target.animation_data.action_slot = slot
            n = max(int(result.figures["frames"]), 1)
            if best is None or c < best[1]:
                best = (w, c, n, dict(result.timings_s))
        wall, cpu, frames = wall + best[0], cpu + best[1], frames + best[2]
        for k, v in best[3].items():
            stages[k] = stages.get(k, 0.0) + v
    return dict(ms_per_frame=1000.0 * wall / frames, cpu_ms_per_frame=1000.0 * cpu / frames, frames=frames,
                stage_ms_per_frame={k: 1000.0 * v / frames for k, v in stages.items() if k != "total"})


def run(addon, target, sizes=SIZES, modes=MODES, log=print):
    """{'rows': [one dict per size], 'goals': GOALS, ...}: the table's data."""
    import bpy
    import bench_database
    scene = bpy.context.scene
    clips = [addon.bridge.armature.read_clip(ob, scene) for ob in bench_database.database_armatures(addon, scene)]
    args = bench_database._settings_args(addon, scene.motion_matching)
    work = pathlib.Path(tempfile.mkdtemp(prefix="pmm_scale_db_"))
    clips_file = work / "clips.pkl"
    # Plain arrays and the core dataclasses: the worker imports core from the checkout.
    clips_file.write_bytes(pickle.dumps(dict(clips=[_plain(c) for c in clips], args=args)))
    rows = []
    store, database_cache = addon.bridge.store, addon.core.database_cache
    saved_key = scene.motion_matching.database_key
    for frames in sizes:
        log(f"  {frames} frames: building in a fresh process ...")
        row = build_size(clips_file, frames, work, log)
        db, problem = database_cache.read(row["cache_path"], row["key"])
        if db is None:
            raise RuntimeError(f"the {frames}-frame cache did not load in Blender: {problem}")
        store.put(db)
        row["bake"] = {}
        for mode in modes:
            bake_ms_per_frame(addon, target, db.key, mode, repeats=1)        # warm-up: the search index
            row["bake"][mode] = bake_ms_per_frame(addon, target, db.key, mode)
        rows.append(row)
        us = row["us_per_search"]
        log(f"  {row['frames']:>7} frames {row['clips']} clips: build {row['build_s']:.1f} s "
            f"(CPU {row['build_cpu_s']:.1f}), peak {row['peak_mb']:.0f} MB, cache load {row['load_s']:.2f} s, "
            f"search {us['auto']:.0f} us ({row['method']}) vs brute {us['brute']:.0f} us = {row['speedup']:.1f}x "
            f"exact {all(row['exact'].values())}; bake " +
            ", ".join(f"{m} {b['ms_per_frame']:.2f} ms/frame (" +
                      " ".join(f"{k} {v:.2f}" for k, v in b["stage_ms_per_frame"].items()) + ")"
                      for m, b in row["bake"].items()))
        store.drop(db.key)                   # free it before the next size
    scene.motion_matching.database_key = saved_key
    shutil.rmtree(work, ignore_errors=True)
    return dict(rows=rows, goals=GOALS, jitter_deg=JITTER_DEG, tempo=TEMPO, search_paths=list(SEARCH_PATHS),
                bake_paths=list(BAKE_PATHS))


def _plain(clip):
    """ClipData as plain dicts and arrays (the add-on's classes live in Blender's module tree)."""
    fields = {f.name: getattr(clip, f.name) for f in dataclasses.fields(clip)}
    fields["skeleton"] = {f.name: getattr(clip.skeleton, f.name) for f in dataclasses.fields(clip.skeleton)}
    return fields


def _clip(core, fields):
    """`_plain`'s dict back as the worker's core.clip.ClipData."""
    fields = dict(fields, skeleton=core.skeleton.Skeleton(**fields["skeleton"]))
    return core.clip.ClipData(**fields)


# ---------------------------------------------------------------------------------------
# Report

GOAL_FRAMES = 100_000                 # the goals hold for one hour of motion (this many frames and more)


def _met(row, value, goal, below=True):
    """' (over)' where a database of GOAL_FRAMES or more misses `goal`."""
    if row["frames"] < GOAL_FRAMES:
        return ""
    return "" if (value <= goal if below else value >= goal) else (" (under)" if not below else " (over)")


def table_lines(result):
    """Markdown table of `run`'s result, with the goals."""
    if not result or "rows" not in result:
        return [f"Not run: {(result or {}).get('error', 'no result')}"]
    g = result["goals"]
    modes = sorted({m for r in result["rows"] for m in r["bake"]})
    lines = ["| frames | clips | build s (CPU) | peak MB | cache load s | search µs (method) | brute µs | speed-up "
             "| search CPU µs | brute CPU µs | CPU speed-up | boxes µs | exact | "
             + " | ".join(f"bake {m} ms/frame" for m in modes) + " |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|" + "---|" * len(modes)]
    for r in result["rows"]:
        us, cpu = r["us_per_search"], r["cpu_us_per_search"]
        boxes = us.get("boxes", us["auto"])
        lines.append(
            f"| {r['frames']:,} | {r['clips']} | {r['build_s']:.1f} ({r['build_cpu_s']:.1f}){_met(r, r['build_s'], g['build_s'])} "
            f"| {r['peak_mb']:.0f}{_met(r, r['peak_mb'], g['peak_mb'])} | {r['load_s']:.2f} (first {r['load_first_s']:.2f})"
            f"{_met(r, r['load_s'], g['load_s'])} "
            f"| {us['auto']:.0f} ({r['method']}){_met(r, us['auto'], g['search_us'])} | {us['brute']:.0f} "
            f"| {r['speedup']:.1f}x{_met(r, r['speedup'], g['speedup'], below=False)} "
            f"| {cpu['auto']:.0f}{_met(r, cpu['auto'], g['search_us'])} | {cpu['brute']:.0f} "
            f"| {r['cpu_speedup']:.1f}x{_met(r, r['cpu_speedup'], g['speedup'], below=False)} | {boxes:.0f} "
            f"| {'yes' if all(r['exact'].values()) else 'NO'} | "
            + " | ".join(f"{r['bake'][m]['ms_per_frame']:.2f}{_met(r, r['bake'][m]['ms_per_frame'], g['bake_ms'])}"
                         for m in modes) + " |")
    lines += ["", f"Goals (issue 16, at 100k frames): build <= {g['build_s']:g} s, peak <= {g['peak_mb']:.0f} MB, "
              f"cache load <= {g['load_s']:g} s, search <= {g['search_us']:g} µs and >= {g['speedup']:g}x brute "
              f"force, bake <= {g['bake_ms']:g} ms/frame; '(over)' and '(under)' mark a figure that misses its goal. "
              f"'boxes': the k-d boxes on every size (the bake's 'auto' scans by brute force up to "
              f"core.search.AUTO_BRUTE_MAX_ROWS candidates).",
              f"The bundled clips tiled: every copy's bones turned by up to {result['jitter_deg']:g} degrees and "
              f"played up to {100 * result['tempo']:g}% faster or slower. Build: core.database.build in a fresh "
              "process (peak: its whole resident memory, the Python, numpy and scipy modules and the clips included). "
              "Cache load: core.database_cache.load of the .npz just written, best of 3 (the first in brackets: the "
              "page cache may not hold the file yet). Search: every search core.matching.simulate made along "
              f"{', '.join(result['search_paths'])} (TANGENT), with its exclusions and gait and repetition row "
              "costs (the repetition cost added per search, as the matcher does, in the timing), "
              "by the bake's index ('auto') against brute force: the mean over the searches of each "
              f"search's best of {SEARCH_REPEATS} interleaved repeats, wall clock and CPU time (BLAS on one thread); 'exact': the same frame and cost for every search. "
              f"Bake: BakeJob along {', '.join(result['bake_paths'])}, keys written, wall ms per simulated "
              "frame, best of 2 by CPU time. A shared machine makes every timing noisy."]
    return lines


def plot(result, path, scale_path=None):
    """One log-log figure of cost against size: bake ms per frame against the drawn path's
    duration (bench_scale_path's result, when given) and build, cache load, search and bake
    against the database's frames."""
    import figures
    plt = figures.plt
    have_path = bool(scale_path and scale_path.get("rows"))
    fig, axes = plt.subplots(1, 2 if have_path else 1, figsize=(10 if have_path else 5.5, 4), squeeze=False)
    if have_path:
        import bench_scale_path
        bench_scale_path.draw_cost_against_length(axes[0, 0], scale_path["rows"])
        axes[0, 0].set_title("against path length")
    ax = axes[0, -1]
    rows = result["rows"]
    frames = [r["frames"] for r in rows]
    series = [("build (s)", [r["build_s"] for r in rows]),
              ("build, CPU (s)", [r["build_cpu_s"] for r in rows]),
              ("cache load (s)", [r["load_s"] for r in rows]),
              ("search (µs)", [r["us_per_search"]["auto"] for r in rows]),
              ("brute-force search (µs)", [r["us_per_search"]["brute"] for r in rows])]
    for mode in sorted({m for r in rows for m in r["bake"]}):
        series.append((f"bake {mode} (ms/frame)", [r["bake"][mode]["ms_per_frame"] for r in rows]))
    for label, values in series:
        ax.loglog(frames, values, "o-", label=label)
    ax.set_xlabel("database frames")
    ax.set_title("against database size")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    figures.save(fig, path, dpi=120)
    return path


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", type=int, default=list(SIZES))
    parser.add_argument("--modes", nargs="+", default=list(MODES))
    parser.add_argument("--json", default=None)
    parser.add_argument("--plot", default=None)
    args = parser.parse_args(argv)
    from devkit import harness
    import bpy
    addon = harness.load_addon()
    harness.sample_scene(addon, 30)
    target = harness.make_character()
    result = run(addon, target, tuple(args.sizes), tuple(args.modes))
    print("\n".join(table_lines(result)))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(result, indent=2))
    if args.plot:
        plot(result, args.plot)
    del bpy


if __name__ == "__main__":
    main()
