"""Bake cost against path length (issue 16, "linear cost"): a winding walk of about 10 s,
1 min and 10 min of drawn time, baked with each facing model; ms per keyed database frame
in total and per stage (BakeResult.timings_s). The per-frame cost should not grow with the
path: every per-frame step (progress, metrics, foot lock, keys) is windowed or indexed.

Used by run_all.py; runs on its own too:

    python benchmarks/bench_scale_path.py [--durations 10 60 600] [--modes TANGENT PACE] [--json out.json]

Each bake is one BakeJob of the scene's request (write_action=True, so key writing is
timed too; the action is removed again). The per-frame cost compared is the CPU time
(time.process_time) after the job's set-up, over the simulated frames; the set-up is a
cost per bake, reported apart. Wall-clock stage timings are noisy on a shared machine.
"""

import argparse
import json
import pathlib
import time

BENCH_DIR = pathlib.Path(__file__).resolve().parent


from devkit import path_suite  # noqa: E402

DURATIONS_S = (10.0, 60.0, 600.0)     # drawn duration of the walk
MODES = ("TANGENT", "PACE")
SPEED_M_S = 1.4
STAGES = ("prepare", "simulate", "pose", "retarget", "foot_locking", "figures", "write")
TARGET_RATIO = 1.2                    # issue 16: per-frame cost within 20% from 10 s to 10 min
REPEATS = 2                           # bakes per path and mode; the best counts


def winding_walk(duration_s, speed_m_s=SPEED_M_S):
    """(points (N, 2), times (N,)) of path_suite.meander about duration_s long at speed_m_s
    (the meander's arc length is about 1.27 times its x extent)."""
    return path_suite.meander(length_m=duration_s * speed_m_s / 1.27, speed=speed_m_s)


def bake_once(addon, target, mode):
    """(BakeResult, seconds) of one bake of the scene's path with facing `mode`; the new
    action is removed and the target's previous action put back."""
    import bpy
    scene = bpy.context.scene
    ad = target.animation_data
    action, slot = (ad.action, ad.action_slot) if ad else (None, None)
    request = addon.bridge.request.from_scene(scene, addon.preferences.usable_cache_directory()[0],
                                              target=target, facing=mode)
    started, cpu_started = time.perf_counter(), time.process_time()
    job = addon.bridge.bake.BakeJob(request)
    prepare_cpu_s = time.process_time() - cpu_started
    result = job.finish()
    seconds, cpu_s = time.perf_counter() - started, time.process_time() - cpu_started
    if result.action is not None:
        bpy.data.actions.remove(result.action)
        target.animation_data.action = action
        if slot is not None:
            target.animation_data.action_slot = slot
    return result, seconds, cpu_s, prepare_cpu_s


def run(addon, target, durations_s=DURATIONS_S, modes=MODES, repeats=REPEATS, log=print):
    """{'rows': [...], 'ratio': {mode: per-frame CPU cost longest / shortest}, 'target_ratio'}.
    The per-frame cost is the CPU time of everything after BakeJob's set-up (simulation,
    pose, feet, figures, keys) over the frames; the set-up (database, rig, path, start pose)
    is once per bake and reported apart. Per path and mode the best of `repeats` bakes by
    that CPU time (other processes share the machine); the stage split is that bake's
    BakeResult.timings_s (wall clock)."""
    from devkit import harness
    position, heading = harness.character_start(addon, target)
    points, times = winding_walk(durations_s[0])
    harness.make_path(addon, path_suite.place(points, position, heading), times, name="Scale Path")
    for mode in modes:
        bake_once(addon, target, mode)                  # warm-up: search index, pace network
    best = {}
    # Repeats interleaved over the lengths: a change of the machine's load hits all of them.
    for repeat in range(repeats):
        for duration in durations_s:
            points, times = winding_walk(duration)
            harness.make_path(addon, path_suite.place(points, position, heading), times, name="Scale Path")
            for mode in modes:
                bake = bake_once(addon, target, mode)
                key = (duration, mode)
                if key not in best or bake[2] - bake[3] < best[key][2] - best[key][3]:
                    best[key] = bake
    rows = []
    for duration in durations_s:
        for mode in modes:
            result, seconds, cpu_s, prepare_cpu_s = best[(duration, mode)]
            f = result.figures
            frames = max(int(f["frames"]), 1)
            stages = {k: 1000.0 * v / frames for k, v in result.timings_s.items() if k != "total"}
            row = dict(duration_s=duration, mode=mode, path_m=float(result.path.length), frames=frames,
                       keyed_frames=int(f.get("keyed_frames", 0)), seconds=seconds, cpu_s=cpu_s,
                       ms_per_frame=1000.0 * seconds / frames, cpu_ms_per_frame=1000.0 * cpu_s / frames,
                       prepare_cpu_ms=1000.0 * prepare_cpu_s,
                       run_cpu_ms_per_frame=1000.0 * (cpu_s - prepare_cpu_s) / frames,
                       stage_ms_per_frame=stages, arrived=bool(f["arrived"]), capped=bool(f["capped"]),
                       max_duration_s=float(f["max_duration_s"]), end_distance_m=float(f["end_distance_m"]))
            rows.append(row)
            log(f"  {duration:6.0f} s {mode:8s} {row['path_m']:7.1f} m {frames:6d} frames "
                f"{row['ms_per_frame']:6.2f} ms/frame (CPU {row['cpu_ms_per_frame']:.2f}, after set-up "
                f"{row['run_cpu_ms_per_frame']:.2f}; set-up {row['prepare_cpu_ms']:.0f} ms)  " +
                " ".join(f"{k} {v:.2f}" for k, v in stages.items()))
    ratio = {}
    for mode in modes:
        per = [r for r in rows if r["mode"] == mode]
        if len(per) >= 2:
            ratio[mode] = per[-1]["run_cpu_ms_per_frame"] / per[0]["run_cpu_ms_per_frame"]
    interleaved = {mode: interleaved_ratio(addon, target, mode, durations_s[0], durations_s[-1], position, heading)
                   for mode in modes} if len(durations_s) >= 2 else {}
    for mode, r in interleaved.items():
        log(f"  interleaved {mode}: simulation {r['short_ms_per_frame']:.3f} -> {r['long_ms_per_frame']:.3f} "
            f"CPU ms/frame ({r['ratio']:.2f}x)")
    return dict(rows=rows, ratio=ratio, interleaved=interleaved, target_ratio=TARGET_RATIO, repeats=repeats)


def interleaved_ratio(addon, target, mode, short_s, long_s, position, heading, chunk_yields=11):
    """The simulation's CPU ms per frame on the long path and on the short one, measured
    in turns in one process (a chunk of the long bake, then a whole short bake, and again)
    so that the machine's load changes hit both alike; each bake's first chunk (its set-up)
    is left out. The CPU time is the bake's own thread's: OpenBLAS's worker threads spin on
    for a while after a multi-threaded product in a bake's set-up, and the process's CPU
    time counted that spin on every short bake (half its cost) and on one chunk in many of
    the long one. {'short_ms_per_frame', 'long_ms_per_frame', 'ratio'}."""
    import bpy
    from devkit import harness

    def job(duration_s):
        points, times = winding_walk(duration_s)
        harness.make_path(addon, path_suite.place(points, position, heading), times, name="Scale Path")
        return addon.bridge.bake.BakeJob(addon.bridge.request.from_scene(
            bpy.context.scene, target=target, facing=mode, write_action=False))

    long_job = job(long_s)
    steps = long_job.steps()
    next(steps)
    short_cpu = short_frames = long_cpu = 0.0
    done = False
    while not done:
        started = time.thread_time()
        for _ in range(chunk_yields):
            if next(steps, None) is None:
                done = True
                break
        long_cpu += time.thread_time() - started
        short_job = job(short_s)
        short_steps = short_job.steps()
        next(short_steps)
        started = time.thread_time()
        for _ in short_steps:
            pass
        short_cpu += time.thread_time() - started
        short_frames += len(short_job.simulation.rows) - 30          # (the first yield: 30 frames)
    long_frames = len(long_job.simulation.rows) - 30
    short_ms, long_ms = 1000.0 * short_cpu / short_frames, 1000.0 * long_cpu / long_frames
    return dict(short_ms_per_frame=short_ms, long_ms_per_frame=long_ms, ratio=long_ms / short_ms,
                short_s=short_s, long_s=long_s)


def table_lines(result):
    """Markdown table of `run`'s result."""
    if not result or "rows" not in result:
        return [f"Not run: {(result or {}).get('error', 'no result')}"]
    stages = [s for s in STAGES if any(s in r["stage_ms_per_frame"] for r in result["rows"])]
    lines = ["| path | facing | length | frames | ms/frame (wall) | CPU ms/frame | CPU ms/frame after set-up | "
             "set-up CPU ms | " + " | ".join(stages) + " | cap | arrived |",
             "|---|---|---|---|---|---|---|---|" + "---|" * len(stages) + "---|---|"]
    for r in result["rows"]:
        d = r["duration_s"]
        label = f"{d / 60:g} min" if d >= 60 else f"{d:g} s"
        lines.append(f"| {label} | {r['mode']} | {r['path_m']:.0f} m | {r['frames']} | {r['ms_per_frame']:.2f} | "
                     f"{r['cpu_ms_per_frame']:.2f} | {r['run_cpu_ms_per_frame']:.2f} | {r['prepare_cpu_ms']:.0f} | "
                     + " | ".join(f"{r['stage_ms_per_frame'].get(s, 0.0):.2f}" for s in stages)
                     + f" | {r['max_duration_s']:.0f} s | {'yes' if r['arrived'] else 'no'} |")
    lines.append("")
    lines.append(f"Stages in wall-clock ms per simulated frame (BakeResult.timings_s); best of {result['repeats']} "
                 f"bakes by CPU time; a shared machine makes wall times noisy.")
    goal = result["target_ratio"]
    for mode, ratio in result["ratio"].items():
        lines.append("")
        lines.append(f"{mode}: longest / shortest per-frame CPU cost after set-up = {ratio:.2f} (separate bakes, "
                     f"as the machine's load was at each)")
    for mode, r in result.get("interleaved", {}).items():
        met = "met" if 1.0 / goal <= r["ratio"] <= goal else "NOT met"
        lines.append("")
        lines.append(f"{mode}, interleaved (chunks of the {r['long_s']:g} s bake in turn with whole {r['short_s']:g} s "
                     f"bakes, one process): simulation {r['short_ms_per_frame']:.3f} -> {r['long_ms_per_frame']:.3f} "
                     f"CPU ms/frame of the bake's thread, {r['ratio']:.2f}x (goal: within {goal - 1:.0%}: {met})")
    return lines


def draw_cost_against_length(ax, rows):
    """Log-log lines on `ax` of the bake's CPU ms per frame against the drawn duration (s),
    one per facing model (rows: this benchmark's result rows)."""
    for mode in sorted({r["mode"] for r in rows}):
        per = [r for r in rows if r["mode"] == mode]
        ax.loglog([r["duration_s"] for r in per], [r["run_cpu_ms_per_frame"] for r in per], "o-",
                  label=f"bake {mode} (CPU ms/frame)")
    ax.set_xlabel("drawn path duration (s)")
    ax.set_ylabel("bake CPU ms per frame (after set-up)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)


def plot(result, path):
    """Log-log plot of ms per frame against drawn duration, one line per facing model."""
    import figures
    plt = figures.plt
    fig, ax = plt.subplots(figsize=(5, 3.5))
    draw_cost_against_length(ax, result["rows"])
    fig.tight_layout()
    figures.save(fig, path, dpi=120)
    return path


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--durations", nargs="+", type=float, default=list(DURATIONS_S))
    parser.add_argument("--modes", nargs="+", default=list(MODES))
    parser.add_argument("--repeats", type=int, default=REPEATS)
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    from devkit import harness
    import bpy
    addon = harness.load_addon()
    harness.sample_scene(addon, 30)
    target = harness.make_character()
    result = run(addon, target, tuple(args.durations), tuple(args.modes), args.repeats)
    print("\n".join(table_lines(result)))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(result, indent=2))
    del bpy


if __name__ == "__main__":
    main()
