"""All benchmarks in one run (`make bench`): speed, motion quality on the path suite, the
paper's Fig. 3 and Fig. 4, top-down plots of the suite and a rendered preview.

    python benchmarks/run_all.py [--output out/bench] [--docs docs/bench] [--quick]

Writes report.md and report.json (every number measured in this run), the figures as PNG
and readme_section.md (the key table, for the README) to the output directory. With
--docs the PNGs the README shows are copied there too. --quick: three paths, no
leave-one-clip-out pace evaluation, fewer search queries (a smoke test, ~1 minute);
--paths, --facing-count and --no-training narrow a run further.

Every bake goes through the add-on's one request/result pair (bridge.request.BakeRequest,
bridge.bake.BakeResult): timings are the results' timings_s, the queries and future
trajectories the figures and the search benchmark use are recorded by the matcher
(BakeRequest.record). The goals in the report are written from devkit/goals.py, the
limits tests/blender/test_bake.py holds the bake to.
"""

import argparse
import datetime
import json
import os
import pathlib
import platform
import shutil
import subprocess
import time

BENCH_DIR = pathlib.Path(__file__).resolve().parent
REPO_DIR = BENCH_DIR.parent

import numpy as np  # noqa: E402

from devkit import goals  # noqa: E402

TIMING_REPEATS = 5          # operator bakes per path and facing mode; the best is reported
FACING_COUNT = 20           # random corner and smooth walks each in the PACE/TANGENT comparison
FACING_SEED = 7
QUICK_PATHS = ("straight_walk", "s_curve", "off_path_start")
FIG4_PATHS = ("s_curve", "zigzag")
PREVIEW_PATH = "s_curve"
DOC_FIGURES = ("fig3_rejoin.png", "fig4_facing.png", "pace_facing.png", "suite_topdown.png", "preview_sheet.png")


def log(*args):
    print(*args, flush=True)


def json_default(o):
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, pathlib.Path):
        return str(o)
    raise TypeError(type(o).__name__)


def git_commit():
    try:
        out = subprocess.run(["git", "-C", str(REPO_DIR), "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, timeout=10)
        dirty = subprocess.run(["git", "-C", str(REPO_DIR), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10)
        return out.stdout.strip() + (" (with local changes)" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def machine_info():
    import bpy
    info = dict(python=platform.python_version(), numpy=np.__version__, blender=bpy.app.version_string,
                machine=platform.machine(), processor=platform.processor() or platform.machine(),
                cpus=os.cpu_count(), system=f"{platform.system()} {platform.release()}")
    try:
        info["load_average_start"] = os.getloadavg()
    except OSError:
        pass
    return info


# ---------------------------------------------------------------------------------------
# Pace network: training time through the operator, and the paper's Fig. 4 numbers

def pace_training(addon):
    """Train the pace network with the operator on the whole database; seconds and report."""
    import bpy
    import bench_pace
    t0 = time.perf_counter()
    result = bpy.ops.motion_matching.train_pace_network()
    seconds = time.perf_counter() - t0
    status = bpy.context.scene.get("motion_matching_pace_status", "")
    return dict(result=sorted(result), seconds=seconds, status=status,
                epochs=bench_pace.train_settings(addon).epochs)


def pace_evaluation(addon, db, output, folds=None):
    """bench_pace's leave-one-clip-out evaluation (per gait future facing error), on the
    add-on's database with the add-on's core."""
    import bench_pace
    settings = bench_pace.train_settings(addon)
    fold_count = min(len(c) for c in bench_pace.GAITS.values())
    if folds:
        fold_count = min(folds, fold_count)
    per_clip, seconds = {}, []
    for fold in range(fold_count):
        held_out = tuple(clips[fold] for clips in bench_pace.GAITS.values())
        out, s = bench_pace.evaluate_fold(addon, db, held_out, settings)
        per_clip.update(out)
        seconds.append(s)
        log(f"  pace fold {fold + 1}/{fold_count}: trained in {s:.1f} s")
    summary = bench_pace.summarise(addon, per_clip)
    bench_pace.plot(addon, summary, output / "pace_facing.png")
    return dict(folds=fold_count, training_seconds=seconds, gaits=summary, settings=vars(settings))


# ---------------------------------------------------------------------------------------
# Report

def fmt(v, digits=3, unit=""):
    if v is None:
        return "n/a"
    if isinstance(v, str):
        return v
    return f"{v:.{digits}f}{unit}"


def suite_summary(records, mode):
    rs = [r for r in records if r["mode"] == mode]
    if not rs:
        return None
    q = [r["quality"] for r in rs]
    frames = sum(r["keyed_frames"] for r in rs)
    seconds = sum(r["operator_s"] for r in rs)
    return dict(
        paths=len(rs), passed=sum(1 for r in rs if not r["failures"]),
        failing={r["path"]: r["failures"] for r in rs if r["failures"]},
        path_error_mean_worst=max(x["path_error_mean_m"] for x in q),
        path_error_max_worst=max(x["path_error_max_m"] for x in q),
        end_distance_worst=max(x["end_distance_m"] for x in q),
        speed_ratio_range=(min(x["speed_ratio"] for x in q), max(x["speed_ratio"] for x in q)),
        foot_sliding_mean=float(np.mean([x["foot_sliding_m_s"] for x in q])),
        foot_sliding_worst=max(x["foot_sliding_m_s"] for x in q),
        max_joint_acceleration_worst=max(x["max_joint_acceleration_m_s2"] for x in q),
        facing_error_worst=max(x["facing_error_mean_deg"] for x in q),
        transitions_per_s_mean=float(np.mean([x["transitions_per_s"] for x in q])),
        planted_toe_height_median_worst=max(x["planted_toe_height_median_m"] or 0.0 for x in q),
        planted_toe_height_median_mean=float(np.mean([x["planted_toe_height_median_m"] or 0.0 for x in q])),
        planted_toe_below_H_fraction_mean=float(np.mean([x["planted_toe_below_H_fraction"] or 0.0 for x in q])),
        planted_toe_speed_mean=float(np.mean([x["planted_toe_speed_mean_m_s"] or 0.0 for x in q])),
        ms_per_frame_overall=1000.0 * seconds / frames, frames_per_s_overall=frames / seconds,
        ms_per_frame_worst=max(r["ms_per_frame"] for r in rs),
        split_ms_per_frame={k: 1000.0 * sum(r["split_s"].get(k, 0.0) for r in rs) / frames
                            for k in rs[0]["split_s"]},
    )


def stall_text(summary):
    """'; stall recoveries T / P' of a PACE/TANGENT summary, where the bakes counted them."""
    stalls = summary.get("stall_recoveries")
    return "" if not stalls else f" (stall recoveries {stalls['TANGENT']} / {stalls['PACE']})"


def key_table(report, figure_dir=""):
    """Markdown lines of the key table."""
    b = report["build"]
    s = report["search"]
    lines = ["| Measure | Measured | Goal |", "|---|---|---|"]
    lines.append(f"| Database build, operator ({b['clips']} clips, {b['candidates']} candidate frames of "
                 f"{b['frames']}, BVH parsing excluded) | {b['operator_s_best']:.2f} s (core build alone "
                 f"{b['core_build_s_best']:.2f} s) | {goals.goal_text('build')} |")
    for label, rows, size in (("bundled", s["bundled"], f"{s['bundled'][0]['frames']:,} frames"),
                              ("100k", s["synthetic_100k"], "100,000 frames")):
        kind = "bake" if any(r["queries"] == "bake" for r in rows) else "blend"
        these = [r for r in rows if r["queries"] == kind]
        methods = ", ".join(f"{r['method']} {r['us_per_query']:.0f} us"
                            + ("" if r["method"] == "brute" else f" ({r['speedup']:.1f}x)") for r in these)
        lines.append(f"| Search per query, {size} ({kind} queries) | {methods} | {goals.goal_text('search')} |")
    for mode in report["suite"]["modes"]:
        ss = report["suite_summary"][mode]
        sp = ss["split_ms_per_frame"]
        lines.append(f"| Bake through the operator, {mode} (suite, {ss['paths']} paths) | "
                     f"{ss['ms_per_frame_overall']:.2f} ms/frame ({ss['frames_per_s_overall']:.0f} frames/s; worst "
                     f"path {ss['ms_per_frame_worst']:.2f}); matching {sp.get('simulate', 0):.2f}, pose + feet "
                     f"{sp.get('pose', 0) + sp.get('foot_locking', 0):.2f}, keyframe writing "
                     f"{sp.get('write', 0):.2f} | {goals.goal_text('ms_per_frame')} |")
    sc = report.get("scale_path") or {}
    for mode, ratio in sc.get("ratio", {}).items():
        per = [r for r in sc["rows"] if r["mode"] == mode]
        ab = sc.get("interleaved", {}).get(mode)
        lines.append(f"| Bake CPU ms/frame (after the set-up) against path length, {mode} | "
                     + ", ".join(f"{r['duration_s']:g} s: {r['run_cpu_ms_per_frame']:.2f}" for r in per)
                     + f" (longest / shortest {ratio:.2f}"
                     + (f"; simulation interleaved {ab['short_s']:g} s vs {ab['long_s']:g} s: {ab['ratio']:.2f}x"
                        if ab else "") + ") | within 20% |")
    pt = report.get("pace_training")
    lines.append("| Pace network training (operator, whole database) | "
                 + (f"{pt['seconds']:.1f} s ({pt['epochs']} epochs, CPU)" if pt and pt.get("seconds") else
                    (pt or {}).get("error", "pace network not available")) + " | - |")
    src = report["suite"]["source_sliding"]["clip_mean_m_s"]
    for mode in report["suite"]["modes"]:
        ss = report["suite_summary"][mode]
        lines.append(f"| Suite quality, {mode}: paths meeting every bake criterion | {ss['passed']} of "
                     f"{ss['paths']} | all |")
        lines.append(f"| {mode}: worst mean / max path error | {ss['path_error_mean_worst']:.3f} / "
                     f"{ss['path_error_max_worst']:.2f} m | {goals.goal_text('path_error')} |")
        lines.append(f"| {mode}: worst end distance; speed / drawn speed | {ss['end_distance_worst']:.2f} m; "
                     f"{ss['speed_ratio_range'][0]:.2f}-{ss['speed_ratio_range'][1]:.2f} | "
                     f"{goals.goal_text('end_speed')} |")
        lines.append(f"| {mode}: toe sliding, mean (worst) vs source mocap | {ss['foot_sliding_mean']:.3f} "
                     f"({ss['foot_sliding_worst']:.3f}) m/s vs {src:.3f} m/s | <= source |")
        srcs = report["suite"]["source_sliding"]
        lines.append(f"| {mode}: planted toe tips (contact frames), height median over paths (worst); share "
                     f"below {100 * report['slide_height_m']:g} cm; speed | {ss['planted_toe_height_median_mean']:.3f} "
                     f"({ss['planted_toe_height_median_worst']:.3f}) m; "
                     f"{100 * ss['planted_toe_below_H_fraction_mean']:.0f}%; {ss['planted_toe_speed_mean']:.2f} m/s | "
                     f"source mocap: {srcs['planted_toe_height_median_m']:.3f} m; "
                     f"{100 * srcs['planted_toe_below_H_fraction']:.0f}%; {srcs['planted_toe_speed_mean_m_s']:.2f} m/s |")
        lines.append(f"| {mode}: max joint acceleration; worst mean facing error | "
                     f"{ss['max_joint_acceleration_worst']:.0f} m/s^2; {ss['facing_error_worst']:.1f} deg | "
                     f"{goals.goal_text('acceleration_facing')} |")
    for set_name, r in (report.get("facing_paths") or {}).items():
        sm = r["summary"]
        e, x, f = (sm[k] for k in ("path_error_mean_m", "path_error_max_m", "facing_error_mean_deg"))
        lines.append(f"| PACE vs TANGENT, {set_name} ({e['paths']} paths): mean path error; max; facing error | "
                     f"{e['tangent_mean']:.3f} -> {e['pace_mean']:.3f} m; {x['tangent_mean']:.2f} -> "
                     f"{x['pace_mean']:.2f} m; {f['tangent_mean']:.1f} -> {f['pace_mean']:.1f} deg (PACE better on "
                     f"{f['better']}, worse on {f['worse']}); finished {sm['finished']['TANGENT']} / "
                     f"{sm['finished']['PACE']}{stall_text(sm)} | no worse; better on curves; all finish |")
    return lines


def quality_table(records, mode, source, slide_height_m):
    lines = [f"| Path | Frames | Path error mean / max (m) | End (m) | Speed (m/s) / drawn | Toe sliding (m/s) "
             f"[source {source['clip_mean_m_s']:.3f}] | Planted toes: height median (m), share below "
             f"{100 * slide_height_m:g} cm, speed "
             f"(m/s) [source {source['planted_toe_height_median_m']:.3f}, "
             f"{100 * source['planted_toe_below_H_fraction']:.0f}%, {source['planted_toe_speed_mean_m_s']:.2f}] | "
             f"Max joint acc. (m/s^2) | Facing error (deg) | Transitions/s | Misses |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in records:
        if r["mode"] != mode:
            continue
        q = r["quality"]
        lines.append(
            f"| {r['path']} | {q['frames']} | {q['path_error_mean_m']:.3f} / {q['path_error_max_m']:.3f} | "
            f"{q['end_distance_m']:.2f} | {q['speed_mean_m_s']:.2f} / {q['drawn_speed_mean_m_s']:.2f} "
            f"(x{q['speed_ratio']:.2f}) | {q['foot_sliding_m_s']:.3f} | {fmt(q['planted_toe_height_median_m'], 3)}, "
            f"{100 * (q['planted_toe_below_H_fraction'] or 0):.0f}%, {fmt(q['planted_toe_speed_mean_m_s'], 2)} | "
            f"{q['max_joint_acceleration_m_s2']:.0f} | "
            f"{q['facing_error_mean_deg']:.1f} | {q['transitions_per_s']:.1f} | "
            f"{', '.join(r['failures']) if r['failures'] else 'none'} |")
    return lines


def timing_table(records, mode):
    import bench_bake
    keys = bench_bake.STAGES + ("operator_other",)
    lines = ["| Path | Frames | Operator ms/frame | frames/s | " + " | ".join(k.replace("_", " ") for k in keys)
             + " |", "|---|---|---|---|" + "---|" * len(keys)]
    for r in records:
        if r["mode"] != mode:
            continue
        sp = r["split_ms_per_frame"]
        lines.append(f"| {r['path']} | {r['keyed_frames']} | {r['ms_per_frame']:.2f} | {r['frames_per_s']:.0f} | "
                     + " | ".join(f"{sp.get(k, 0.0):.3f}" for k in keys) + " |")
    return lines


def search_table(rows):
    lines = ["| Frames (candidates) | Queries | Method | us/query | Speed-up vs brute | Index build (s) | Same frame "
             "as brute |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['frames']:,} ({r['candidates']:,}) | {r['queries']} ({r['count']}) | {r['method']} | "
                     f"{r['us_per_query']:.1f} | {r['speedup']:.1f}x | {r['build_s']:.3f} | "
                     f"{r['agrees_with_brute']} |")
    return lines


def unfinished_bakes(facing_paths):
    """{(set, mode): [(path, figures)]} of the PACE/TANGENT comparison's bakes that ended
    further than goals.END_DISTANCE_M from the path's end."""
    out = {}
    for set_name, r in facing_paths.items():
        for name, per_mode in r["paths"].items():
            for mode, f in per_mode.items():
                if f["end_distance_m"] > goals.END_DISTANCE_M:
                    out.setdefault((set_name, mode), []).append((name, f))
    return out


def rejoin_offset(report):
    """How far off the path the re-join comparison's bakes started (m, measured)."""
    return max(r["start_offset_m"] for r in report["rejoin"].values())


def write_report(report, output, figure_links):
    b = report["build"]
    m = report["machine"]
    suite = report["suite"]
    lines = [
        "# Benchmark report", "",
        f"Generated {report['date']} by `make bench` (benchmarks/run_all.py{' --quick' if report['quick'] else ''}) "
        f"at commit {report['commit']}, in {report['runtime_s']:.0f} s. Blender {m['blender']} (bpy module), "
        f"Python {m['python']}, numpy {m['numpy']}, {m['cpus']} CPUs ({m['processor']}, {m['system']}); load "
        f"average at start {', '.join(f'{x:.1f}' for x in m.get('load_average_start', ()))}, at end "
        f"{', '.join(f'{x:.1f}' for x in m.get('load_average_end', ()))}. Every number below was measured in "
        f"this run; timings are best-of-N wall times and move with the machine's load.", "",
        "## Key figures", ""] + key_table(report) + [
        "", "## Speed", "",
        "### Database build", "",
        f"The {b['clips']} bundled ACCAD clips ({b['source_clips']} source clips, mirrored: {b['mirrored']}; "
        f"{b['source_frames']} source frames) become {b['frames']} database frames at {b['database_fps']:g} Hz, "
        f"{b['candidates']} of them candidates ({b['nbytes'] / 2**20:.1f} MiB). BVH import took "
        f"{report['import_s']:.2f} s before (not counted). Best / median of {len(b['operator_s'])} runs:", "",
        "| Step | Best (s) | Median (s) |", "|---|---|---|",
        f"| `build_database` operator, store cleared, fresh cache directory (reads the F-curves, builds, "
        f"writes the .npz) | {b['operator_s_best']:.3f} | {b['operator_s_median']:.3f} |",
        f"| reading the armatures' F-curves (`bridge.armature.read_clip`) | {b['read_clips_s_best']:.3f} | "
        f"{b['read_clips_s_median']:.3f} |",
        f"| `core.database.build` alone | {b['core_build_s_best']:.3f} | {b['core_build_s_median']:.3f} |",
        f"| `build_database` operator, loading its cache | {b['operator_cached_s_best']:.3f} | "
        f"{b['operator_cached_s_median']:.3f} |", "",
        "### Search per query", "",
        "Exact nearest neighbour with the current neighbourhood excluded; interleaved repeats, best of 5. "
        "'bake' queries are the ones the suite's bakes made (recorded by the matcher, BakeRequest.record); 'blend' and "
        "'noisy' are benchmarks/bench_search.py's controller-like queries on the same features. The 100,000 "
        "frame database is bench_search's synthetic motion-like one.", ""] + search_table(
        report["search"]["bundled"] + report["search"]["synthetic_100k"]) + [""]
    lines += ["### Bake time per frame", "",
              f"Through `bpy.ops.motion_matching.bake()` at {goals.FPS} fps (database rate, no resampling). "
              f"Operator ms/frame is the best of {report['timing_repeats']} bakes over the keyed frames (wall time "
              "around the operator call); the split (ms per frame) is that same bake's BakeResult.timings_s "
              "(`bridge.bake.result_for`): prepare (database, rig, path as baked, start pose), simulate (the "
              "matching, `core.matching`), pose (`core.output.assemble`, inertialization and FK), foot locking "
              "(`core.footlock.lock_feet`), figures (`core.metrics`), write (resampling and "
              "`bridge.action_writer.write_action`), and what the operator does beyond the bake (operator other: "
              "building the request, the Results panel's figures, reports).", ""]
    for mode, w in suite["warm_up"].items():
        lines.append(f"- First bake of the session, {mode} (search index build"
                     f"{', pace network load' if mode == 'PACE' else ''}): {w['seconds']:.2f} s for {w['frames']} "
                     f"frames (not in the tables).")
    lines.append("")
    for mode in suite["modes"]:
        lines += [f"#### {mode}", ""] + timing_table(suite["records"], mode) + [""]
    import bench_scale_path
    lines += ["### Bake cost against path length", "",
              "benchmarks/bench_scale_path.py: a winding walk of about 10 s, 1 min and 10 min of drawn time "
              "(path_suite.meander), one BakeJob each with keys written, Max Length automatic. The per-frame "
              "cost should not grow with the path (issue 16: within 20% from 10 s to 10 min). "
              "Plot: [scale_path.png](scale_path.png)", ""] + bench_scale_path.table_lines(report.get("scale_path")) + [""]
    import bench_scale_database
    lines += ["### Cost against database size", "",
              "benchmarks/bench_scale_database.py: the bundled clips tiled, each copy jittered, to about 10k, 50k "
              "and 100k database frames (one hour of motion). Plot (log-log, with the path length cost): "
              "[scale.png](scale.png)", ""] + bench_scale_database.table_lines(report.get("scale_database")) + [""]
    import bench_import
    lines += ["### Import of many BVH clips", "",
              "benchmarks/bench_import.py: the bundled clips copied to 200 files, imported in one Import Mocap "
              "call into an empty scene, and the same files through Blender's own importer file by file in "
              "the scene (the add-on's import before issue 16).", ""] + bench_import.table_lines(
                  report.get("import_scale")) + [""]
    lines += ["### Pace network training", ""]
    pt = report.get("pace_training")
    if pt and pt.get("seconds"):
        lines.append(f"`motion_matching.train_pace_network` on the whole database: {pt['seconds']:.1f} s "
                     f"({pt['epochs']} epochs, PyTorch on the CPU); {pt['status']}.")
    else:
        lines.append(f"Not trained: {(pt or {}).get('error', suite['pace_message'])}.")
    pe = report.get("pace_evaluation")
    if pe and pe.get("training_seconds"):
        lines.append(f"Leave-one-clip-out folds (below): {', '.join(f'{s:.1f}' for s in pe['training_seconds'])} s "
                     f"each.")
    slide_cm = f"{100 * report['slide_height_m']:g} cm"
    lines += ["", "## Motion quality on the path suite", "",
              "Read back from Blender after each bake (frame_set on the baked rig: world heads and toe tips of "
              "every bone), measured against the path as baked (BakeResult.path: clamped speeds, pacing, arrival). "
              f"Path errors are hips-to-path distances {goals.goal_text('skip')}; speed and facing over the walk "
              "(after 1 s, before the last 1.5 m); toe sliding is the MANN height-weighted measure at the toe tips "
              f"(H = {slide_cm}); the source mocap's own value is the mean over "
              f"the source clips ({suite['source_sliding']['clip_mean_m_s']:.3f} m/s; frame-weighted "
              f"{suite['source_sliding']['frame_weighted_m_s']:.3f}, per clip "
              f"{suite['source_sliding']['clip_min_m_s']:.3f}-{suite['source_sliding']['clip_max_m_s']:.3f}). "
              f"'Misses' lists the goals (devkit/goals.py) a path does not meet (incl. "
              f"{goals.goal_text('ms_per_frame')}).", ""]
    if not suite["pace_available"]:
        lines += [f"PACE: pace network not available ({suite['pace_message']}); TANGENT only.", ""]
    for mode in suite["modes"]:
        lines += [f"### {mode} facing" + (" (pace network, " + suite["pace_message"] + ")" if mode == "PACE" else
                                          " (path tangent)"), ""]
        lines += quality_table(suite["records"], mode, suite["source_sliding"], report["slide_height_m"]) + [""]
    src = suite["source_sliding"]
    for mode in suite["modes"]:
        ss = report["suite_summary"][mode]
        if ss["planted_toe_height_median_mean"] > 2.0 * src["planted_toe_height_median_m"] + 0.01:
            lines += [f"**Note ({mode}):** on contact frames the baked toe tips stand "
                      f"{ss['planted_toe_height_median_mean']:.3f} m above the floor (median, mean over the paths) "
                      f"against {src['planted_toe_height_median_m']:.3f} m in the source mocap; only "
                      f"{100 * ss['planted_toe_below_H_fraction_mean']:.0f}% of planted toe samples are below the "
                      f"measure's H = {slide_cm} ({100 * src['planted_toe_below_H_fraction']:.0f}% in the source), "
                      f"so the "
                      f"height-weighted sliding figure above undercounts: the feet float rather than slide.", ""]
    rj = report["rejoin"]
    start_offset = rejoin_offset(report)
    skip = max(r["quality"]["skip_s"] for r in rj.values())
    lines += [f"### Re-joining from {start_offset:.1f} m off the path: DIRECT vs BLEND future (TANGENT facing)", "",
              f"| Future | First within {goals.REJOIN_M:g} m of the path (s) | Overshoot past the path (m) | Path "
              f"error after {skip:g} s, mean / max (m) | Facing error (deg) | Max joint acc. (m/s^2) | Toe sliding "
              "(m/s) |",
              "|---|---|---|---|---|---|---|"]
    for tm, r in rj.items():
        q = r["quality"]
        lines.append(f"| {tm} | {fmt(r['rejoin_s'], 2)} | {r['overshoot_m']:.2f} | {q['path_error_mean_m']:.3f} / "
                     f"{q['path_error_max_m']:.3f} | {q['facing_error_mean_deg']:.1f} | "
                     f"{q['max_joint_acceleration_m_s2']:.0f} | {q['foot_sliding_m_s']:.3f} |")
    fpaths = report.get("facing_paths")
    if fpaths:
        lines += ["", "### PACE against TANGENT facing, path by path", "",
                  "benchmarks/bench_facing_paths.py: each path baked both ways (simulated and posed as the operator "
                  "does, no action written); the suite and random walks with sharp corners or smooth curves "
                  f"(path_suite.random_paths, seed {report['facing_seed']}). One search decision that goes another "
                  "way changes a whole bake, so single paths differ by chance; the random sets show what is "
                  "systematic.", "",
                  f"| Paths | Count | Finished within {goals.END_DISTANCE_M:g} m of the end: TANGENT / PACE | Path "
                  "error mean (m): "
                  "TANGENT -> PACE | PACE better / worse | Path error max (m) | better / worse | Facing error (deg) | "
                  "better / worse |", "|---|---|---|---|---|---|---|---|---|"]
        for set_name, r in fpaths.items():
            sm = r["summary"]
            cells = [f"{sm[k]['tangent_mean']:.{d}f} -> {sm[k]['pace_mean']:.{d}f} | {sm[k]['better']} / {sm[k]['worse']}"
                     for k, d in (("path_error_mean_m", 3), ("path_error_max_m", 3), ("facing_error_mean_deg", 1))]
            finished = f"{sm['finished']['TANGENT']} / {sm['finished']['PACE']}{stall_text(sm)}"
            lines.append(f"| {set_name} | {sm['path_error_mean_m']['paths']} | {finished} | " + " | ".join(cells) + " |")
        unfinished = unfinished_bakes(fpaths)
        if unfinished:
            lines += ["", f"Bakes that did not finish (hips further than {goals.END_DISTANCE_M:g} m from the path's "
                          "end when the bake stopped):", ""]
            lines += [f"- {set_name}, {mode}: " + "; ".join(
                f"{name} {f['end_distance_m']:.2f} m short after {f['duration_s']:.0f} s"
                + (" (stopped at the Max Length cap)" if f.get("capped") else "") for name, f in bakes)
                for (set_name, mode), bakes in unfinished.items()]
        untimed = fpaths.get("corners_untimed")
        if untimed:
            sm = untimed["summary"]
            lines += ["", f"Without drawing time (corners_untimed, Speed {report['untimed_speed_m_s']:.1f} m/s) PACE "
                          f"slows before the corners (core.pace_speed): desired speed "
                          f"{sm['desired_speed_mean_m_s']['tangent_mean']:.2f} -> "
                          f"{sm['desired_speed_mean_m_s']['pace_mean']:.2f} m/s, walked "
                          f"{sm['speed_mean_m_s']['tangent_mean']:.2f} -> {sm['speed_mean_m_s']['pace_mean']:.2f} m/s "
                          f"(means over the paths"
                          + ("; they include the bakes that did not finish" if any(
                              set_name == "corners_untimed" for set_name, _ in unfinished) else "") + ")."]
        lines.append("")
    lines += ["", "## Pace network: future facing on held-out clips (the paper's Fig. 4 in numbers)", ""]
    if pe and pe.get("gaits"):
        lines += [f"benchmarks/bench_pace.py's evaluation, {pe['folds']} leave-one-clip-out folds: mean absolute "
                  f"error (degrees) of the future facing 1/3-1 s ahead on clips the network did not see.", "",
                  "| Gait | Samples | Pace network | As baked (gate + turn-rate envelope) | Path tangent | Path tangent "
                  "under the envelope | Hold current offset | Already moving: network / tangent |",
                  "|---|---|---|---|---|---|---|---|"]
        for gait, g in pe["gaits"].items():
            mm, md = g["moving_now_mean_deg"], g["mean_deg"]
            lines.append(f"| {gait} | {g['samples']} | {md['network']:.1f} | {md['bake']:.1f} | {md['tangent']:.1f} "
                         f"| {md['limited_tangent']:.1f} | {md['hold']:.1f} | {fmt(mm['network'], 1)} / "
                         f"{fmt(mm['tangent'], 1)} |")
    else:
        lines.append((pe or {}).get("error", "pace network not available") if pe else
                     "Not run (--quick)." if report["quick"] else "pace network not available")
    import bench_shot_review
    lines += [""] + bench_shot_review.report_lines(report.get("shot_review"))
    import bench_directing
    lines += [""] + bench_directing.report_lines(report.get("directing"))
    import bench_ground
    lines += [""] + bench_ground.report_lines(report.get("ground"))
    lines += ["", "## Figures", ""]
    for title, link in figure_links:
        lines.append(f"- [{title}]({link})")
    pv = report.get("preview", {})
    lines += ["", "## Rendered preview", ""]
    if pv.get("engine"):
        lines.append(f"{pv['path']} ({pv['mode']} facing), frames {', '.join(map(str, pv['frames']))}, rendered "
                     f"headless with {pv['engine']} in {pv['seconds']:.1f} s: [preview_sheet.png](preview_sheet.png)"
                     + (f" (failed first: {pv['errors']})" if pv.get("errors") else ""))
    else:
        lines.append(f"Rendering failed: {pv.get('errors') or pv.get('error')}")
    lines.append("")
    (output / "report.md").write_text("\n".join(lines))


def readme_section(report, docs_prefix):
    lines = ["## Benchmarks", "",
             f"`make bench` runs every benchmark on the bundled data (about {max(1, round(report['runtime_s'] / 60))} "
             f"minutes on {report['machine']['cpus']} CPU cores) and writes `out/bench/report.md` (all tables: build, "
             f"search, bake time per path and its split, quality per path, DIRECT vs BLEND re-joining, the pace "
             f"network's held-out evaluation), `report.json` and the figures; "
             f"`.venv/bin/python benchmarks/run_all.py --docs {docs_prefix}` also refreshes the images below. "
             f"Key figures of the latest report ({report['date'][:10]}, commit {report['commit']}, Blender "
             f"{report['machine']['blender']} as a Python module, every number measured in that run):", ""]
    lines += key_table(report)
    src = report["suite"]["source_sliding"]
    for mode in report["suite"]["modes"]:
        ss = report["suite_summary"][mode]
        if ss["planted_toe_height_median_mean"] > 2.0 * src["planted_toe_height_median_m"] + 0.01:
            lines += ["", f"Note ({mode}): planted toe tips stand {ss['planted_toe_height_median_mean']:.3f} m above "
                          f"the floor (median) against {src['planted_toe_height_median_m']:.3f} m in the source mocap, "
                          f"so the height-weighted toe sliding (which ignores toes above "
                          f"{100 * report['slide_height_m']:g} cm) undercounts."]
    lines += ["",
              f"Fig. 3: the future trajectory of a character {rejoin_offset(report):.0f} m off the path, heading "
              "straight for the nearest "
              "path point (DIRECT, with its corner) against the cosine re-connection (BLEND); (a) evaluated, (b, c) "
              "as queried while baking the off-path start.", "",
              f"![Fig. 3: DIRECT vs BLEND future trajectory]({docs_prefix}/fig3_rejoin.png)", "",
              "Fig. 4: future facing at the queried positions along curvy paths, path tangent against the pace "
              "network, and the offsets over time; then the same comparison in numbers on clips the network never "
              "saw (leave one clip out, per gait).", "",
              f"![Fig. 4: future facing, tangent vs pace network]({docs_prefix}/fig4_facing.png)", "",
              f"![Fig. 4 in numbers: held-out facing error per gait]({docs_prefix}/pace_facing.png)", "",
              "The path suite from above: drawn path, baked hips and toe contacts.", "",
              f"![The path suite from above]({docs_prefix}/suite_topdown.png)", "",
              "A baked result rendered headless (Workbench), side and top cameras following the character.", "",
              f"![Rendered preview]({docs_prefix}/preview_sheet.png)", ""]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------

def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", default="out/bench")
    parser.add_argument("--docs", default=None, help="copy the README's PNGs to this directory (e.g. docs/bench)")
    parser.add_argument("--quick", action="store_true", help="smoke test: 3 paths, no pace evaluation")
    parser.add_argument("--paths", nargs="+", default=None, help="bake only these suite paths (path_suite.SUITE)")
    parser.add_argument("--facing-count", type=int, default=None,
                        help=f"random corner and smooth walks each for PACE vs TANGENT (default {FACING_COUNT}, "
                             f"--quick 5; 0 skips the comparison)")
    parser.add_argument("--no-training", action="store_true",
                        help="skip the pace network training and its leave-one-clip-out evaluation")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    output = pathlib.Path(args.output).resolve()
    output.mkdir(parents=True, exist_ok=True)
    (output / "paths").mkdir(exist_ok=True)

    from devkit import harness  # sets BLENDER_USER_RESOURCES before bpy loads
    import bpy
    import bench_bake
    import bench_database
    import figures
    from devkit import path_suite
    from devkit import render_preview

    report = dict(date=datetime.datetime.now().isoformat(timespec="seconds"), commit=git_commit(),
                  quick=args.quick, machine=machine_info(), timing_repeats=TIMING_REPEATS, facing_seed=FACING_SEED)
    addon = harness.load_addon()
    report["slide_height_m"] = addon.core.metrics.SLIDE_HEIGHT_M
    log("importing the bundled clips ...")
    t0 = time.perf_counter()
    harness.import_database_scene()
    report["import_s"] = time.perf_counter() - t0
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = bench_bake.FPS, 1.0
    target = harness.make_character()

    log("database build ...")
    report["build"] = bench_database.time_build(addon, repeats=5)
    db = harness.database(addon)
    log(f"  operator {report['build']['operator_s_best']:.2f} s, core {report['build']['core_build_s_best']:.2f} s")

    log("baking the path suite ...")
    paths = tuple(args.paths) if args.paths else QUICK_PATHS if args.quick else tuple(path_suite.SUITE)
    suite, data = bench_bake.run_suite(addon, db, target, paths=paths, log=log, timing_repeats=TIMING_REPEATS)
    report["suite"] = suite
    report["suite_summary"] = {m: suite_summary(suite["records"], m) for m in suite["modes"]}
    rejoin, rejoin_data = bench_bake.rejoin_comparison(addon, db, target, log=log)
    report["rejoin"] = rejoin
    facing_count = args.facing_count if args.facing_count is not None else 5 if args.quick else FACING_COUNT
    if suite["pace_available"] and facing_count > 0:
        import bench_facing_paths
        log("PACE against TANGENT, path by path ...")
        report["untimed_speed_m_s"] = scene.motion_matching.speed
        report["facing_paths"] = bench_facing_paths.compare(
            addon, db, target, bench_facing_paths.path_sets(facing_count, seed=FACING_SEED), log=log)

    log("bake cost against path length ...")
    try:
        import bench_scale_path
        durations = (10.0, 60.0) if args.quick else bench_scale_path.DURATIONS_S
        modes = tuple(m for m in bench_scale_path.MODES if m in suite["modes"])
        report["scale_path"] = bench_scale_path.run(addon, target, durations, modes, log=log)
        bench_scale_path.plot(report["scale_path"], output / "scale_path.png")
    except Exception as e:  # noqa: BLE001  (the report says what failed)
        report["scale_path"] = dict(error=f"{type(e).__name__}: {e}")

    log("cost against database size ...")
    try:
        import bench_scale_database
        sizes = (10_000, 50_000) if args.quick else bench_scale_database.SIZES
        modes = tuple(m for m in bench_scale_database.MODES if m in suite["modes"])
        report["scale_database"] = bench_scale_database.run(addon, target, sizes, modes, log=log)
        bench_scale_database.plot(report["scale_database"], output / "scale.png", report.get("scale_path"))
    except Exception as e:  # noqa: BLE001  (the report says what failed)
        report["scale_database"] = dict(error=f"{type(e).__name__}: {e}")

    log("search ...")
    recorded = [q for (mode, _), d in data.items() for q in d["queries"]]
    report["search"] = dict(
        bundled=bench_database.time_search_bundled(addon, db, recorded, n_queries=300 if args.quick else 1000),
        synthetic_100k=bench_database.time_search_synthetic(addon, 100_000, n_queries=100 if args.quick else 300))
    for r in report["search"]["bundled"] + report["search"]["synthetic_100k"]:
        log(f"  {r['frames']:>7} {r['queries']:>6} {r['method']:>12} {r['us_per_query']:8.1f} us "
            f"{r['speedup']:5.1f}x exact={r['agrees_with_brute']}")

    log("figures ...")
    figure_links = []
    figure_links.append((f"Fig. 3: future trajectory, DIRECT vs BLEND, {rejoin_offset(report):.0f} m off the path",
                         pathlib.Path(figures.fig3(addon.core, output / "fig3_rejoin.png", rejoin_data,
                                                   offset_m=round(rejoin_offset(report)))).name))
    fig4_mode = "PACE" if suite["pace_available"] else "TANGENT"
    examples = [(name, data[(fig4_mode, name)]) for name in FIG4_PATHS if (fig4_mode, name) in data]
    if not examples:
        example = paths[min(1, len(paths) - 1)]
        examples = [(example, data[(fig4_mode, example)])]
    figure_links.append(("Fig. 4: future facing, path tangent vs pace network"
                         + ("" if suite["pace_available"] else " (pace network not available)"),
                         pathlib.Path(figures.fig4(output / "fig4_facing.png", examples,
                                                   suite["pace_available"])).name))
    main_mode = "PACE" if suite["pace_available"] else "TANGENT"
    items = []
    for mode in suite["modes"]:
        for r in suite["records"]:
            if r["mode"] != mode:
                continue
            p = figures.suite_plot(output / "paths" / f"{r['path']}_{mode.lower()}.png", r["path"],
                                   data[(mode, r["path"])], r)
            figure_links.append((f"Top-down: {r['path']} ({mode})", f"paths/{pathlib.Path(p).name}"))
            if mode == main_mode:
                items.append((r["path"], data[(mode, r["path"])], r))
    if (output / "scale_path.png").exists():
        figure_links.append(("Bake cost per frame against path length (log-log)", "scale_path.png"))
    if (output / "scale.png").exists():
        figure_links.append(("Cost against path length and database size (log-log)", "scale.png"))
    figure_links.insert(2, (f"The path suite from above ({main_mode})",
                            pathlib.Path(figures.suite_grid(output / "suite_topdown.png", items)).name))

    log("rendered preview ...")
    preview_path = PREVIEW_PATH if PREVIEW_PATH in paths else paths[0]
    try:
        record, d = bench_bake.bake_path(addon, db, target, preview_path, main_mode, keep_action=True,
                                         timing_repeats=1)
        pv = render_preview.render_preview(target, d, output, scene.motion_matching.frame_start,
                                           title=f"{preview_path}, {main_mode} facing: side and top cameras "
                                                 f"following the character (1 m checker)")
        pv.update(path=preview_path, mode=main_mode)
    except Exception as e:  # noqa: BLE001  (the report says what failed)
        pv = dict(error=f"{type(e).__name__}: {e}")
    report["preview"] = pv
    log(f"  {pv.get('engine') or pv}")

    log("shot review (issue 17) ...")
    try:
        import bench_shot_review
        report["shot_review"] = bench_shot_review.run(addon, harness, db, target, output, render_preview, log=log)
    except Exception as e:  # noqa: BLE001  (the report says what failed)
        report["shot_review"] = dict(error=f"{type(e).__name__}: {e}")

    log("directing (issue 18) ...")
    try:
        import bench_directing
        report["directing"] = bench_directing.run(addon, harness, db, target, output, log=log)
    except Exception as e:  # noqa: BLE001  (the report says what failed)
        report["directing"] = dict(error=f"{type(e).__name__}: {e}")

    log("walking on the ground (issue 26) ...")
    try:
        import bench_ground
        report["ground"] = bench_ground.run(addon, harness, db, target, output, render_preview, log=log,
                                            rigs=("capture",) if args.quick else bench_ground.RIGS,
                                            facings=("TANGENT",) if args.quick else bench_ground.FACINGS)
    except Exception as e:  # noqa: BLE001  (the report says what failed)
        report["ground"] = dict(error=f"{type(e).__name__}: {e}")

    # Training needs PyTorch, not the shipped network: tried even when PACE bakes were not
    # possible (after the bakes, so that they used the shipped network).
    if args.no_training:
        report["pace_training"] = dict(error="not run (--no-training)")
    else:
        log("pace network training (operator) ...")
        try:
            report["pace_training"] = pace_training(addon)
            if report["pace_training"]["result"] != ["FINISHED"]:
                report["pace_training"] = dict(error=f"the operator returned {report['pace_training']['result']}")
            pt = report["pace_training"]
            log(f"  {pt['seconds']:.1f} s" if "seconds" in pt else f"  {pt.get('error')}")
        except Exception as e:  # noqa: BLE001  (the report says what failed)
            report["pace_training"] = dict(error=f"{type(e).__name__}: {e}")
    if args.quick or args.no_training:
        report["pace_evaluation"] = dict(error=f"Not run ({'--quick' if args.quick else '--no-training'}).")
    else:
        log("pace network evaluation (leave one clip out) ...")
        try:
            report["pace_evaluation"] = pace_evaluation(addon, db, output)
            figure_links.insert(2, ("Fig. 4 in numbers: future facing error on held-out clips per gait",
                                    "pace_facing.png"))
        except Exception as e:  # noqa: BLE001
            report["pace_evaluation"] = dict(error=f"pace network evaluation failed: {type(e).__name__}: {e}")

    log("import of many clips ...")       # last: it empties the scene
    try:
        import bench_import
        report["import_scale"] = bench_import.run(addon, clips=40 if args.quick else 200, compare=not args.quick,
                                                  log=log)
    except Exception as e:  # noqa: BLE001  (the report says what failed)
        report["import_scale"] = dict(error=f"{type(e).__name__}: {e}")

    try:
        report["machine"]["load_average_end"] = os.getloadavg()
    except OSError:
        pass
    report["runtime_s"] = time.perf_counter() - started
    write_report(report, output, figure_links)
    (output / "report.json").write_text(json.dumps(report, indent=2, default=json_default))
    docs_prefix = "docs/bench"
    (output / "readme_section.md").write_text(readme_section(report, docs_prefix))
    if args.docs:
        docs = pathlib.Path(args.docs)
        docs.mkdir(parents=True, exist_ok=True)
        for name in DOC_FIGURES:
            if (output / name).exists():
                shutil.copy2(output / name, docs / name)
    log(f"wrote {output / 'report.md'} and report.json in {report['runtime_s']:.0f} s")


if __name__ == "__main__":
    main()
