"""Import time of many BVH clips (issue 16: 200 clips in 15 s or less).

The bundled ACCAD clips are copied under new names until there are `--clips` files (200 by
default: 39 clips about 5 times, some 46k frames) and imported in one Import Mocap call
into an empty scene, as the file browser calls it. With --compare (the default), the same
files are also imported the way the add-on did before: Blender's BVH importer called file
by file in the scene itself (each clip then pays for scene updates over every clip before
it, and Blender's importer writes each keyframe from Python). Both runs are in the same
process, one after the other; timings are wall-clock seconds.

Used by run_all.py (make bench); runs on its own too:

    python benchmarks/bench_import.py [--clips 200] [--no-compare] [--json out.json]
"""

import argparse
import json
import pathlib
import shutil
import tempfile
import time

BENCH_DIR = pathlib.Path(__file__).resolve().parent

ACCAD_DIR = BENCH_DIR.parent / "data" / "mocap" / "accad_male2"
GOAL_S = 15.0                   # issue 16: 200 clips in at most this


def clip_files(folder, count):
    """`count` copies of the bundled ACCAD clips in `folder` (names made unique); their paths."""
    sources = sorted(ACCAD_DIR.glob("*.bvh"))
    paths = []
    for n in range(count):
        source = sources[n % len(sources)]
        path = pathlib.Path(folder) / f"{source.stem}_{n // len(sources)}.bvh"
        shutil.copy(source, path)
        paths.append(path)
    return paths


def frame_count(addon, paths):
    return sum(addon.core.bvh.read_header(str(p)).frame_count for p in paths)


def time_operator(paths):
    """Seconds for one Import Mocap call on `paths` (one directory) in an empty scene."""
    import bpy
    bpy.ops.wm.read_homefile(use_empty=True)
    started = time.perf_counter()
    result = bpy.ops.motion_matching.import_mocap(directory=str(paths[0].parent),
                                                  files=[{"name": p.name} for p in paths])
    seconds = time.perf_counter() - started
    if result != {'FINISHED'} or len(bpy.data.objects) != len(paths):
        raise RuntimeError(f"import_mocap returned {result} with {len(bpy.data.objects)} objects")
    return seconds


def time_blender_importer_in_scene(paths, factor=0.01):
    """Seconds for Blender's BVH importer called file by file into the scene (the add-on's
    import before issue 16, without its own checks)."""
    import bpy
    bpy.ops.wm.read_homefile(use_empty=True)
    started = time.perf_counter()
    for p in paths:
        bpy.ops.import_anim.bvh(filepath=str(p), target='ARMATURE', global_scale=factor, frame_start=1,
                                use_fps_scale=False, update_scene_fps=False, update_scene_duration=False,
                                rotate_mode='NATIVE', axis_forward='-Z', axis_up='Y')
    return time.perf_counter() - started


def run(addon, clips=200, compare=True, log=print):
    """{'clips', 'frames', 'operator_s', 'blender_importer_in_scene_s' (with compare), 'goal_s'}."""
    folder = tempfile.mkdtemp(prefix="pmm_bench_import_")
    try:
        paths = clip_files(folder, clips)
        out = dict(clips=clips, frames=frame_count(addon, paths), goal_s=GOAL_S)
        out["operator_s"] = time_operator(paths)
        log(f"  Import Mocap: {clips} clips ({out['frames']} frames) in {out['operator_s']:.1f} s")
        if compare:
            out["blender_importer_in_scene_s"] = time_blender_importer_in_scene(paths)
            log(f"  Blender's importer file by file in the scene (before): {out['blender_importer_in_scene_s']:.1f} s")
        return out
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def table_lines(result):
    """Markdown lines for the report."""
    if not result:
        return ["(not run)"]
    if "error" in result:
        return [f"(failed: {result['error']})"]
    lines = ["| import | clips | frames | seconds | ms per clip |", "|---|---:|---:|---:|---:|",
             f"| Import Mocap (one call) | {result['clips']} | {result['frames']} | {result['operator_s']:.1f} | "
             f"{1000 * result['operator_s'] / result['clips']:.0f} |"]
    if "blender_importer_in_scene_s" in result:
        s = result["blender_importer_in_scene_s"]
        lines.append(f"| before: Blender's importer file by file in the scene | {result['clips']} | {result['frames']} "
                     f"| {s:.1f} | {1000 * s / result['clips']:.0f} |")
    met = "met" if result["operator_s"] <= result["goal_s"] else "NOT met"
    lines += ["", f"Goal: {result['clips']} clips in at most {result['goal_s']:g} s: {met}."]
    return lines


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", type=int, default=200)
    parser.add_argument("--no-compare", action="store_true", help="skip the run with Blender's importer alone")
    parser.add_argument("--json", help="write the result here")
    args = parser.parse_args(argv)
    from devkit import harness
    addon = harness.load_addon()
    result = run(addon, args.clips, compare=not args.no_compare)
    print("\n".join(table_lines(result)))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
