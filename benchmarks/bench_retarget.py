"""Baking onto other rigs: per target rig (the capture skeleton itself, a renamed and
re-rolled copy of it, Blender's Rigify meta-rig and a Rigify-generated rig), a 10 s
walk baked through the operator, read back from the rig's deformation bones.

Used by run_all.py (the "Baking onto other rigs" table); runs on its own too:

    python benchmarks/bench_retarget.py [--output out/bench]     # `make bench` runs it

writes retarget.md (the table), retarget.json and rigify_preview/preview_sheet.png (the
Rigify-generated rig walking the demo path, rendered headless).

Per rig: the operator's wall time for the bake (best of `repeats`), the retargeting
stage's share per baked frame (BakeResult.timings_s["retarget"]), the path error of the
hips, toe-tip sliding, the share of moving frames with a toe on the floor, the lowest toe
(sinking), and for the renamed copy the largest joint distance to the plain bake.
"""

import argparse
import json
import pathlib
import time

BENCH_DIR = pathlib.Path(__file__).resolve().parent

import numpy as np  # noqa: E402

from devkit import goals  # noqa: E402

FPS = goals.FPS
WALK_M, WALK_SPEED_M_S = 14.0, 1.4          # a 10 s walk
RETARGET_MS_PER_FRAME = 0.3                 # issue 15's goals
RIGIFY_BAKE_S = 1.0
# Deformation bones judged per rig kind: hips, thighs and toes (the toes' tails touch the floor).
DEFORM = {
    "capture": ("Hips", "LeftUpLeg", "RightUpLeg", "LeftToeBase", "RightToeBase"),
    "renamed": tuple("mixamorig:" + n for n in ("Hips", "LeftUpLeg", "RightUpLeg", "LeftToeBase", "RightToeBase")),
    "metarig": ("spine", "thigh.L", "thigh.R", "toe.L", "toe.R"),
    "rigify": ("DEF-spine", "DEF-thigh.L", "DEF-thigh.R", "DEF-toe.L", "DEF-toe.R"),
}
LABELS = {"capture": "capture skeleton (plain bake)", "renamed": "capture skeleton renamed, re-rolled",
          "metarig": "Rigify meta-rig", "rigify": "Rigify-generated rig (DEF bones)"}


def make_rigs(harness):
    """{kind: armature object}, every rig standing in its rest pose 3 m from the next."""
    import bpy
    rigs = {}
    for kind, x in (("capture", 0.0), ("renamed", 0.0)):
        ob = harness.make_character(f"bench_{kind}")
        ob.animation_data_clear()
        for pb in ob.pose.bones:
            pb.location, pb.rotation_euler, pb.rotation_quaternion = (0, 0, 0), (0, 0, 0), (1, 0, 0, 0)
        rigs[kind] = ob
    copy = rigs["renamed"]
    bpy.ops.object.select_all(action='DESELECT')
    bpy.context.view_layer.objects.active = copy
    bpy.ops.object.mode_set(mode='EDIT')
    for k, eb in enumerate(copy.data.edit_bones):
        eb.roll += 0.4 + 0.37 * k
    bpy.ops.object.mode_set(mode='OBJECT')
    for bone in copy.data.bones:
        bone.name = "mixamorig:" + bone.name
    bpy.ops.preferences.addon_enable(module='rigify')
    bpy.ops.object.select_all(action='DESELECT')
    bpy.ops.object.armature_human_metarig_add()
    rigs["metarig"] = bpy.context.object
    rigs["metarig"].name = "bench_metarig"
    bpy.ops.object.armature_human_metarig_add()
    meta = bpy.context.object
    before = set(bpy.data.objects)
    bpy.ops.pose.rigify_generate()
    rig = next(ob for ob in bpy.data.objects if ob not in before and ob.type == 'ARMATURE')
    rig.name = "bench_rigify"
    meta.hide_set(True)
    rigs["rigify"] = rig
    bpy.context.view_layer.update()
    return rigs


def start_of(addon, db, ob):
    import bpy
    scene = bpy.context.scene
    return addon.bridge.target.character_start(ob, db, scene, scene.motion_matching.frame_start)


def bake_rig(addon, harness, db, kind, ob, repeats=3, points=None, times=None):
    """One rig's figures (dict) and its read-back (hips (T, 3), toe tips (T, 2, 3)).
    points, times: a world path (N, 2) m and drawing times (N,) s; default a straight
    10 s walk from where the rig stands."""
    import bpy
    from devkit import path_suite
    if points is None:
        position, heading = start_of(addon, db, ob)
        points, times = path_suite.straight(WALK_M, WALK_SPEED_M_S)
        points = path_suite.place(points, position, heading)
    harness.make_path(addon, points, times)
    scene = bpy.context.scene
    scene.motion_matching.target = ob
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        bpy.ops.motion_matching.bake()
        walls.append(time.perf_counter() - t0)
    action = ob.animation_data.action
    result = addon.bridge.bake.result_for(action.name)
    names = DEFORM[kind]
    heads, tips = harness.read_back(ob, action, names[:3], names[3:])
    metrics = addon.core.metrics
    hips = heads[:, 0]
    error = metrics.distance_to_polyline(hips[:, :2], result.path.points)[FPS:]
    frames = len(hips)
    retarget_s = result.timings_s.get("retarget")
    record = dict(rig=kind, label=LABELS[kind], bones=len(ob.data.bones), frames=frames,
                  operator_s_best=min(walls), operator_ms_per_frame=1000 * min(walls) / frames,
                  retarget_ms_per_frame=None if retarget_s is None else 1000 * retarget_s / frames,
                  scale=None if retarget_s is None else float(addon.bridge.retarget.retargeter(
                      ob, db, scene).scale),
                  path_error_mean_m=float(error.mean()), path_error_max_m=float(error.max()),
                  foot_sliding_m_s=metrics.foot_sliding(tips, FPS),
                  toe_on_floor=float(np.mean(np.min(tips[FPS:-FPS, :, 2], axis=1) < 0.025)),
                  lowest_toe_m=float(tips[..., 2].min()), nan=bool(not np.all(np.isfinite(heads))))
    return record, dict(hips=hips, heads=heads, path_points=result.path.points,
                        heading=result.simulation.root_heading)


def rigify_preview(addon, harness, db, rig, out_dir, render_preview):
    """The Rigify rig baked along the demo path (data/paths/demo_path.json), rendered as a
    contact sheet of its deformation bones (render_preview); its figures and the sheet."""
    import bpy
    from tools import path_files
    points, times = path_files.read_points_file(str(BENCH_DIR.parent / "data" / "paths" / "demo_path.json"))
    record, data = bake_rig(addon, harness, db, "rigify", rig, repeats=1, points=np.asarray(points)[:, :2],
                            times=times)
    pv = render_preview.render_preview(rig, data, out_dir, bpy.context.scene.motion_matching.frame_start,
                                       title="Rigify-generated rig (its DEF bones) along the demo path, TANGENT "
                                             "facing: side and top cameras (1 m checker)")
    pv["figures"] = record
    return pv


def run(addon, harness, db, log=print, repeats=3):
    """{"records": [...], "exactness_m": largest joint distance renamed vs plain}, and the rigs."""
    import bpy
    bpy.context.scene.motion_matching.direction_mode = 'TANGENT'
    rigs = make_rigs(harness)
    records, data = [], {}
    for kind, ob in rigs.items():
        record, d = bake_rig(addon, harness, db, kind, ob, repeats=repeats)
        records.append(record)
        data[kind] = d
        log(f"  {kind:8s} {record['operator_s_best']:.3f} s, retarget "
            f"{record['retarget_ms_per_frame'] or 0:.3f} ms/frame, path {record['path_error_mean_m']:.3f} m, "
            f"sliding {record['foot_sliding_m_s'] * 100:.2f} cm/s")
    exact = float(np.linalg.norm(data["capture"]["heads"] - data["renamed"]["heads"], axis=-1).max())
    log(f"  renamed copy vs plain bake: {exact * 100:.4f} cm")
    return dict(records=records, exactness_m=exact, walk_m=WALK_M, walk_speed_m_s=WALK_SPEED_M_S), rigs


def table(result):
    """Markdown lines of the per-rig table."""
    rows = ["| Target rig | Bones | Operator bake (s) | Retarget (ms/frame) | Scale | Path error mean / max (m) "
            "| Toe sliding (cm/s) | Toe on floor | Lowest toe (m) |", "|---|---|---|---|---|---|---|---|---|"]
    for r in result["records"]:
        retarget = "-" if r["retarget_ms_per_frame"] is None else f"{r['retarget_ms_per_frame']:.3f}"
        scale = "-" if r["scale"] is None else f"{r['scale']:.3f}"
        rows.append(f"| {r['label']} | {r['bones']} | {r['operator_s_best']:.3f} | {retarget} | {scale} | "
                    f"{r['path_error_mean_m']:.3f} / {r['path_error_max_m']:.3f} | "
                    f"{r['foot_sliding_m_s'] * 100:.2f} | {r['toe_on_floor']:.2f} | {r['lowest_toe_m']:.3f} |")
    rows += ["", f"A {result['walk_m']:.0f} m walk at {result['walk_speed_m_s']} m/s (about 10 s, "
             f"{result['records'][0]['frames']} frames at {FPS} fps), TANGENT facing, best of the operator bakes; "
             f"judged on each rig's deformation bones read back from Blender. Goals: retargeting "
             f"<= {RETARGET_MS_PER_FRAME} ms per baked frame, the bake onto the Rigify rig < {RIGIFY_BAKE_S:.0f} s. "
             f"The renamed, re-rolled copy reproduces the plain bake within "
             f"{result['exactness_m'] * 100:.4f} cm (goal 1 cm)."]
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", default=None, help="write retarget.md, retarget.json and rigify_preview/ here")
    parser.add_argument("--no-preview", action="store_true", help="skip the rendered preview")
    args = parser.parse_args(argv)
    from devkit import harness
    import bpy
    addon = harness.load_addon()
    harness.import_database_scene()
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = FPS, 1.0
    scene.motion_matching.direction_mode = 'TANGENT'
    result, rigs = run(addon, harness, harness.database(addon))
    output = pathlib.Path(args.output) if args.output else None
    lines = ["# Baking onto other rigs (retargeting)", ""] + table(result)
    if output is not None and not args.no_preview:
        from devkit import render_preview
        output.mkdir(parents=True, exist_ok=True)
        pv = rigify_preview(addon, harness, harness.database(addon), rigs["rigify"], output / "rigify_preview",
                            render_preview)
        result["preview"] = pv
        lines += ["", f"The Rigify-generated rig along the demo path, rendered headless with {pv.get('engine')}: "
                      f"[rigify_preview/preview_sheet.png](rigify_preview/preview_sheet.png)" if pv.get("sheet") else
                  f"Rigify preview failed: {pv.get('errors')}"]
    print("\n".join(lines))
    if output is not None:
        output.mkdir(parents=True, exist_ok=True)
        (output / "retarget.md").write_text("\n".join(lines) + "\n")
        (output / "retarget.json").write_text(json.dumps(result, indent=2, default=lambda o: o.item() if hasattr(o, "item") else str(o)))


if __name__ == "__main__":
    main()
