"""Real assets: per capture library (the bundled ACCAD clips, the Bandai Namco Research
Motiondataset in ../shared, both in one database) and per target rig as users bring them
(an imported clip of the library, a Rigify-generated rig, a Mixamo-style character as
other tools' FBX files import it: rotated 90 deg about X at scale 0.01 with a skinned mesh
and a T-pose action, and Blender's meta-rig with a skinned mesh through a glTF round trip),
one S-curve walk baked through the operator, read back from Blender in world space; and
every suite path (devkit/path_suite.py) on the Bandai Namco takes alone, onto a clip of
the library (a library without stops or many turning walks: the stride warp,
core/stride_warp.py, keeps the drawn speed and stops at the end).

    python benchmarks/bench_real_assets.py [--output out/bench]     # `make bench` runs it

writes real_assets.md and real_assets.json. The Bandai Namco data is CC BY-NC 4.0: it is read
from ../shared/data/mocap/bandai_dataset1 for this benchmark only, never copied into data/.
A library that cannot be built says why in its row (the message the user would see).
"""

import argparse
import json
import pathlib
import tempfile
import time

BENCH_DIR = pathlib.Path(__file__).resolve().parent

import numpy as np  # noqa: E402

from devkit import goals, path_suite  # noqa: E402

FPS = goals.FPS
PATH_NAME = "s_curve"
BANDAI_DIR = BENCH_DIR.parents[1] / "shared" / "data" / "mocap" / "bandai_dataset1"
LIBRARIES = ("ACCAD", "Bandai Namco", "ACCAD + Bandai Namco")
RIGS = ("capture", "rigify", "mixamo_fbx", "gltf")
LABELS = {"capture": "a clip of the library", "rigify": "Rigify-generated rig (DEF bones)",
          "mixamo_fbx": "Mixamo-style FBX import (Rx 90, scale 0.01, mesh)",
          "gltf": "meta-rig with a mesh, glTF round trip"}
_META = ("spine", "thigh.L", "thigh.R", "shin.L", "shin.R", "foot.L", "foot.R", "spine.003", "spine.006",
         "upper_arm.L", "upper_arm.R")


def library_files(name):
    accad = sorted((BENCH_DIR.parent / "data" / "mocap" / "accad_male2").glob("*.bvh"))
    bandai = sorted(BANDAI_DIR.glob("*.bvh"))
    return {"ACCAD": accad, "Bandai Namco": bandai, "ACCAD + Bandai Namco": accad + bandai}[name]


def build_library(harness, name):
    """Import the library's files and build; (seconds, message or None)."""
    import bpy
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = FPS, 1.0
    scene.motion_matching.direction_mode = 'TANGENT'
    files = library_files(name)
    if not files:
        return 0.0, f"no files found (looked in {BANDAI_DIR})"
    started = time.perf_counter()
    try:
        for path in files:
            bpy.ops.motion_matching.import_mocap(filepath=str(path))
        bpy.ops.object.select_all(action='DESELECT')
        bpy.ops.motion_matching.build_database()
    except RuntimeError as error:        # the operator's report: what the user would read
        return time.perf_counter() - started, str(error).strip().splitlines()[-1]
    return time.perf_counter() - started, None


def make_rig(harness, addon, db, library, kind, folder):
    """(rig, judged bone names (hips first), toe bone names) of target `kind`, for the
    database `db` of `library`."""
    import bpy
    names = list(db.bone_names)
    roles = db.roles
    toes = [names[roles["left_toe"]], names[roles["right_toe"]]]
    if kind in ("capture", "mixamo_fbx"):
        # A walk of the library whose skeleton the database holds (its first clip's), imported again.
        first = next(path for path in library_files(library) if path.stem in db.clip_names[0] or
                     db.clip_names[0] in path.stem)
        ob = harness.import_clips_outside([first])[0]
        ob.animation_data_clear()
        for pb in ob.pose.bones:
            pb.location, pb.rotation_quaternion, pb.rotation_euler = (0, 0, 0), (1, 0, 0, 0), (0, 0, 0)
        ob.name = f"bench_{kind}"
        judged = [names[roles["hips"]]] + [n for n in names if n != names[roles["hips"]]]
        if kind == "mixamo_fbx":
            harness.add_skinned_body(ob, names, radius_m=0.04)
            for bone in ob.data.bones:
                bone.name = "mixamorig:" + bone.name
            judged, toes = ["mixamorig:" + n for n in judged], ["mixamorig:" + n for n in toes]
            harness.key_rest_pose(ob)
            harness.as_other_tools_import(ob)
        return ob, judged, toes
    if kind == "rigify":
        ob = harness.make_rigify_rig("bench_rigify")
        return ob, ["DEF-" + n for n in _META], ["DEF-toe.L", "DEF-toe.R"]
    rig, body = harness.make_metarig_character("bench_gltf")
    rig, _ = harness.gltf_round_trip(rig, body, folder)
    return rig, list(_META), ["toe.L", "toe.R"]


SUITE_LIBRARY = "Bandai Namco"     # the library whose suite table is written


def bake_rig(harness, addon, db, library, kind, folder, path_name=PATH_NAME):
    """Figures (dict) of suite path `path_name` baked onto a fresh rig of `kind`, read back."""
    import bpy
    ob, judged, toes = make_rig(harness, addon, db, library, kind, folder)
    scene = bpy.context.scene
    scene.motion_matching.target = ob
    harness.suite_path(addon, path_name, ob)
    started = time.perf_counter()
    bpy.ops.motion_matching.bake()
    wall = time.perf_counter() - started
    action = ob.animation_data.action
    result = addon.bridge.bake.result_for(action.name)
    heads, tips = harness.read_back(ob, action, judged, toes)
    metrics = addon.core.metrics
    hips = heads[:, 0]
    error = metrics.distance_to_polyline(hips[:, :2], result.path.points)[int(goals.skip_s(path_name) * FPS):]
    progress = harness.progress_along(addon, result.path, hips[:, :2])
    moving = (np.arange(len(hips)) >= FPS) & (progress < result.path.length - 1.5)
    speed = metrics.smoothed_speed(hips[:, :2], FPS)[moving].mean()
    frames = len(hips)
    scale = result.simulation.stride_scale
    return dict(rig=kind, label=LABELS[kind], path=path_name, frames=frames,
                stride_scale_max=float(np.max(scale)), end_reason=result.simulation.end_reason, operator_s=wall, ms_per_frame=1000 * wall / frames,
                path_error_mean_m=float(error.mean()), path_error_max_m=float(error.max()),
                speed_ratio=float(speed / path_speed(result.path, progress[moving])),
                foot_sliding_m_s=metrics.foot_sliding(tips, FPS),
                results_sliding_m_s=float(result.figures["foot_sliding_m_s"]),
                max_joint_acceleration_m_s2=metrics.max_joint_acceleration(heads, 0, FPS),
                end_distance_m=float(np.linalg.norm(hips[-1, :2] - result.path.points[-1])),
                lowest_toe_m=float(tips[..., 2].min()), warnings=list(result.warnings),
                accad_share=clip_share(db, result.simulation.rows, "Male2"))


def path_speed(path, progress):
    return float(path.speed_at(progress).mean())


def clip_share(db, rows, library_prefix):
    """Share (0-1) of the played database rows (N,) from clips whose name starts with
    library_prefix (the bundled ACCAD clips: 'Male2')."""
    names = np.array(db.clip_names)
    played = names[db.clip_index[np.asarray(rows)]]
    return float(np.mean([n.startswith(library_prefix) for n in played]))


def run(harness, addon, log=print):
    records, suite_records = [], []
    with tempfile.TemporaryDirectory(prefix="pmm_real_assets_") as folder:
        for library in LIBRARIES:
            build_s, problem = build_library(harness, library)
            if problem is not None:
                log(f"  {library}: not built: {problem}")
                records.append(dict(library=library, build_s=build_s, problem=problem))
                continue
            db = harness.database(addon)
            log(f"  {library}: {len(db.clip_names)} clips built in {build_s:.1f} s")
            for kind in RIGS:
                record = bake_rig(harness, addon, db, library, kind, folder)
                record.update(library=library, build_s=build_s, clips=len(db.clip_names))
                records.append(record)
                log(f"    {kind:10s} {record['ms_per_frame']:.2f} ms/frame, path {record['path_error_mean_m']:.3f} m, "
                    f"sliding {record['foot_sliding_m_s']:.3f} (Results {record['results_sliding_m_s']:.3f}) m/s, "
                    f"acc {record['max_joint_acceleration_m_s2']:.0f} m/s^2")
            if library == SUITE_LIBRARY:
                suite = [bake_rig(harness, addon, db, library, "capture", folder, name) for name in path_suite.SUITE]
                for record in suite:
                    record.update(library=library, build_s=build_s, clips=len(db.clip_names))
                    log(f"    suite {record['path']:15s} speed x{record['speed_ratio']:.2f}, "
                        f"acc {record['max_joint_acceleration_m_s2']:.0f} m/s^2, end {record['end_distance_m']:.2f} m")
                suite_records.extend(suite)
    return dict(records=records, path=PATH_NAME, suite=suite_records, suite_library=SUITE_LIBRARY)


def met(r):
    ok = (r["path_error_mean_m"] <= goals.PATH_ERROR_MEAN_M and r["end_distance_m"] <= goals.END_DISTANCE_M
          and r["path_error_max_m"] <= goals.path_error_max_m(r["path"])
          and abs(r["speed_ratio"] - 1.0) <= goals.SPEED_RATIO_TOLERANCE
          and r["max_joint_acceleration_m_s2"] <= goals.MAX_JOINT_ACCELERATION_M_S2
          and r["lowest_toe_m"] > -0.01)
    return "met" if ok else "NOT met"


def table(result):
    rows = ["| Library | Target rig | Build (s) | Bake (s; ms/frame) | Path error mean / max (m) | Speed / drawn "
            "| Toe sliding read back (Results) (m/s) | Max joint acc. (m/s^2) | End (m) | Lowest toe (m) | ACCAD frames "
            "| Limits |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in result["records"]:
        if "problem" in r:
            rows.append(f"| {r['library']} | - | {r['build_s']:.1f} | not built: {r['problem']} "
                        f"| | | | | | | | NOT met |")
            continue
        rows.append(f"| {r['library']} | {r['label']} | {r['build_s']:.1f} | {r['operator_s']:.2f}; "
                    f"{r['ms_per_frame']:.2f} | {r['path_error_mean_m']:.3f} / {r['path_error_max_m']:.3f} | "
                    f"{r['speed_ratio']:.2f} | {r['foot_sliding_m_s']:.3f} ({r['results_sliding_m_s']:.3f}) | "
                    f"{r['max_joint_acceleration_m_s2']:.0f} | {r['end_distance_m']:.2f} | {r['lowest_toe_m']:.3f} | "
                    f"{r['accad_share']:.0%} | {met(r)} |")
    rows += ["", f"The suite's `{result['path']}` path (TANGENT facing, {FPS} fps) baked through the operator once per "
             f"rig, judged on the rig's bones read back from Blender in world space. Build: import and build through "
             f"the operators. Limits: path error mean <= {goals.PATH_ERROR_MEAN_M} m, end <= {goals.END_DISTANCE_M} m, "
             f"speed within {goals.SPEED_RATIO_TOLERANCE:.0%} of drawn, joint acceleration <= "
             f"{goals.MAX_JOINT_ACCELERATION_M_S2:.0f} m/s^2, no toe below -1 cm."]
    return rows


def suite_table(result):
    """The suite paths on SUITE_LIBRARY's own rig, one row per path."""
    rows = [f"## {result['suite_library']} alone, every suite path onto a clip of the library", "",
            "| Path | Frames | Path error mean / max (m) | Speed / drawn | Toe sliding (m/s) | Max joint acc. (m/s^2) "
            "| End (m) | Ended | Largest stride scale | Limits |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in result["suite"]:
        rows.append(f"| {r['path']} | {r['frames']} | {r['path_error_mean_m']:.3f} / {r['path_error_max_m']:.3f} | "
                    f"{r['speed_ratio']:.2f} | {r['foot_sliding_m_s']:.3f} | {r['max_joint_acceleration_m_s2']:.0f} | "
                    f"{r['end_distance_m']:.2f} | {r['end_reason']} | {r['stride_scale_max']:.2f} | {met(r)} |")
    rows += ["", "TANGENT facing, path errors after the path's skip time (devkit/goals.py), the largest path "
             "error limit per path as the suite's (0.7 m on the zigzag)."]
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", default=None, help="write real_assets.md and real_assets.json here")
    args = parser.parse_args(argv)
    from devkit import harness
    addon = harness.load_addon()
    result = run(harness, addon)
    lines = ["# Real assets", ""] + table(result) + ([""] + suite_table(result) if result["suite"] else [])
    print("\n".join(lines))
    if args.output is not None:
        output = pathlib.Path(args.output)
        output.mkdir(parents=True, exist_ok=True)
        (output / "real_assets.md").write_text("\n".join(lines) + "\n")
        (output / "real_assets.json").write_text(json.dumps(result, indent=2, default=str))


if __name__ == "__main__":
    main()
