"""Walking on the ground for `make bench` (issue 26): the "ground" table and a rendered side
view of the stair climb and the hill walk.

The four test grounds of devkit/grounds.py (10 deg ramp, rolling hill up to 15 deg,
staircase 8 x 0.17 x 0.28 m, kerb 0.15 m), an 8 m walk across each baked through the
operator onto the capture rig and a Rigify rig, both facing models, read back in world
space with the surface under the feet raycast (devkit.grounds.ground_figures): planted
contact median / 95th percentile (cm), the deepest leg joint or toe tip below the surface
(mm), the hips' largest vertical acceleration against the same rig's flat bake. And the
ground sampling's cost (BakeResult.timings_s['ground']) per baked frame on a terrain of
about 50k triangles.

    python benchmarks/bench_ground.py [--output out/bench] [--no-rigify]      # this section alone
"""

import argparse
import pathlib
import time

import numpy as np

from devkit import grounds

FACINGS = ("TANGENT", "PACE")
RIGS = ("capture", "rigify")
COST_REPEATS = 3                  # terrain bakes for the sampling cost; the best is reported
RENDERED = ("stairs_8x0.17m", "hill_15deg")
RENDER_COLUMNS = 6
SHEET = "ground_side_view.png"
TABLE = "ground.md"


def walker(addon, harness, db, kind, target):
    """{ob, path, frame, bones} of rig `kind` ('capture': `target`; 'rigify': a Rigify rig
    made here) with its walk (devkit.grounds.walk_path)."""
    import bpy
    if kind == "capture":
        ob, bones = target, grounds.capture_leg_bones(db, target)
    else:
        ob = bpy.data.objects.get("BenchRigifyRig") or harness.make_rigify_rig("BenchRigifyRig",
                                                                               location=(-2.0, 4.0, 0.0))
        bones = grounds.RIGIFY_BONES
    path, frame = grounds.walk_path(addon, ob, f"Ground Walk {kind}")
    return dict(ob=ob, path=path, frame=frame, bones=bones, kind=kind)


def measure(addon, w, fps, log):
    """Rows (one per ground) of walker `w`'s bakes at the scene's facing, each
    devkit.grounds.ground_figures plus path error, warnings and bake seconds."""
    import bpy
    settings = bpy.context.scene.motion_matching
    flat = grounds.bake_read(addon, w)
    rows = []
    for name, build in grounds.GROUNDS.items():
        ob = build(w["frame"])
        try:
            settings.ground_object = ob
            started = time.perf_counter()
            hips, joints, tips, planted, result = grounds.bake_read(addon, w)
            seconds = time.perf_counter() - started
            figures = grounds.ground_figures(grounds.Surface(ob), hips, joints, tips, planted, flat, fps)
            figures.update(ground=name, rig=w["kind"], facing=settings.direction_mode, seconds=seconds,
                           path_error_mean_m=result.figures["path_error_mean_m"],
                           path_error_max_m=result.figures["path_error_max_m"],
                           arrived=bool(result.figures["arrived"]),
                           hips_rise_m=float(hips[-1, 2] - flat[0][-1, 2]),
                           warnings=[t for t in result.warnings if "ground" in t.lower() or "step" in t.lower()])
            rows.append(figures)
            log(f"  {w['kind']:8} {settings.direction_mode:8} {name:15} contact "
                f"{100 * figures['contact_median_m']:.2f} / {100 * figures['contact_p95_m']:.2f} cm, penetration "
                f"{1000 * figures['penetration_m']:.1f} mm, hips accel {figures['hips_accel_ratio']:.2f}x flat")
        finally:
            settings.ground_object = None
            bpy.data.objects.remove(ob)
    return rows


def sampling_cost(addon, harness, w, log, repeats=COST_REPEATS):
    """The ground sampling's cost on a terrain of about devkit.grounds.TERRAIN_TRIANGLES
    triangles under walker `w`'s walk: {triangles, frames, ground_ms (best of `repeats`),
    ms_per_frame, bake_ms_per_frame (the whole bake's, for scale)}."""
    import bpy
    settings = bpy.context.scene.motion_matching
    ob = grounds.terrain(w["frame"])
    try:
        settings.ground_object = ob
        settings.target, settings.path = w["ob"], w["path"]
        best = None
        for _ in range(repeats):
            result = harness.bake(addon, write_action=False)
            frames = len(result.keyed.rotations)
            ground_s = result.timings_s["ground"]
            if best is None or ground_s < best[0]:
                best = (ground_s, frames, result.timings_s["total"] + result.timings_s.get("prepare", 0.0))
        ground_s, frames, total_s = best
        cost = dict(triangles=grounds.triangle_count(ob), frames=frames, ground_ms=1000 * ground_s,
                    ms_per_frame=1000 * ground_s / frames, bake_ms_per_frame=1000 * total_s / frames,
                    limit_ms_per_frame=grounds.SAMPLING_MS_PER_FRAME_MAX)
        log(f"  terrain {cost['triangles']} triangles: sampling {cost['ground_ms']:.0f} ms for {frames} frames, "
            f"{cost['ms_per_frame']:.2f} ms per baked frame")
        return cost
    finally:
        settings.ground_object = None
        bpy.data.objects.remove(ob)


def harness_db(addon):
    from devkit import harness
    return harness.database(addon)


def render_side_views(addon, w, output, render_preview, names=RENDERED, columns=RENDER_COLUMNS,
                      engines=('BLENDER_WORKBENCH', 'CYCLES')):
    """A contact sheet (output/SHEET) of walker `w` (capture rig) from its right, one row per
    ground of `names`, the ground mesh rendered as baked on (render_preview's cameras, stick
    figure and compositing; its flat checker floor left out). {sheet, engine, seconds, errors}."""
    import bpy
    scene = bpy.context.scene
    settings = scene.motion_matching
    folder = pathlib.Path(output) / "ground_frames"
    folder.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    result = dict(errors={}, engine=None)
    collection = bpy.data.collections.new("Ground Preview")
    scene.collection.children.link(collection)
    hidden = [ob for ob in scene.objects if not ob.hide_render and ob.type != 'ARMATURE']
    for ob in hidden:
        ob.hide_render = True
    built = render_preview.build_stick_figure(w["ob"], collection)
    sun = bpy.data.objects.new("ground_preview_sun", bpy.data.lights.new("ground_preview_sun", 'SUN'))
    sun.data.energy = 3.0
    sun.rotation_euler = (np.radians(40), np.radians(10), np.radians(30))
    collection.objects.link(sun)
    cam = render_preview.make_camera(collection, "ground_preview_side", 4.2)
    built += [sun, cam]
    target, ad = w["ob"], w["ob"].animation_data
    restore = (ad.action, ad.action_slot) if ad is not None and ad.action is not None else None
    saved_frame, saved_camera = scene.frame_current, scene.camera
    rows, labels = [], []
    try:
        for engine in engines:
            try:
                render_preview.setup_render(scene, engine)
                rows, labels = [], []
                for name in names:
                    ground = grounds.GROUNDS[name](w["frame"])
                    render_preview.paint(ground, (0.78, 0.76, 0.70, 1.0))
                    try:
                        settings.ground_object, settings.target, settings.path = ground, target, w["path"]
                        assert bpy.ops.motion_matching.bake() == {'FINISHED'}
                        keyed = addon.bridge.bake.result_for(target.animation_data.action.name).keyed
                        hips = keyed.world_positions[:, harness_db(addon).roles["hips"]]
                        index = np.linspace(0, len(hips) - 1, columns + 2)[1:-1].round().astype(int)
                        frames = [settings.frame_start + int(i) for i in index]
                        heading = w["frame"][1]          # the walk is straight: the camera keeps its side
                        rise = float(np.max(keyed.world_positions[:, :, 2]) - np.min(keyed.world_positions[:, :, 2]))
                        cam.data.ortho_scale = max(4.2, rise + 2.6)
                        rows.append(render_preview.render_frames(
                            scene, cam, frames,
                            [lambda i=i: render_preview.place_side(cam, hips[i], heading,
                                                                   render_preview.SIDE_AIM_M + hips[i, 2] - hips[0, 2])
                             for i in index], folder, name))
                        fps = scene.render.fps / scene.render.fps_base
                        labels = [f"{(f - settings.frame_start) / fps:.1f} s" for f in frames]
                    finally:
                        settings.ground_object = None
                        bpy.data.objects.remove(ground)
                result["engine"] = engine
                break
            except Exception as e:  # noqa: BLE001  (report the error; try the next engine)
                result["errors"][engine] = f"{type(e).__name__}: {e}"
        if result["engine"] is not None:
            result["sheet"] = render_preview.compose(
                rows, labels, [n.split("_")[0] for n in names], pathlib.Path(output) / SHEET,
                "Walking on the ground, capture rig, Path Tangent: the stair climb and the hill walk from the right")
        result["seconds"] = time.perf_counter() - started
        return result
    finally:
        scene.frame_set(saved_frame)
        scene.camera = saved_camera
        if restore is not None:
            ad.action, ad.action_slot = restore
        elif target.animation_data is not None:
            target.animation_data.action = None
        for ob in hidden:
            ob.hide_render = False
        for ob in built:
            bpy.data.objects.remove(ob)
        bpy.data.collections.remove(collection)


def run(addon, harness, db, target, output, render_preview, log=print, rigs=RIGS, facings=FACINGS, render=True):
    """The ground section: {rows (rig x facing x ground), cost, preview, errors}; writes
    output/TABLE (and output/SHEET when rendering works here)."""
    import bpy
    scene = bpy.context.scene
    settings = scene.motion_matching
    fps = scene.render.fps / scene.render.fps_base
    saved = (settings.direction_mode, settings.target, settings.path, settings.ground_object,
             settings.ground_collection)
    report = dict(rows=[], errors={}, walk_m=grounds.WALK_M, walk_speed_m_s=grounds.WALK_SPEED_M_S)
    try:
        settings.ground_object, settings.ground_collection = None, None
        walkers = {}
        for kind in rigs:
            try:
                walkers[kind] = walker(addon, harness, db, kind, target)
            except Exception as e:  # noqa: BLE001  (the report says what failed)
                report["errors"][kind] = f"{type(e).__name__}: {e}"
        for kind, w in walkers.items():
            for facing in facings:
                settings.direction_mode = facing
                try:
                    report["rows"] += measure(addon, w, fps, log)
                except Exception as e:  # noqa: BLE001
                    report["errors"][f"{kind} {facing}"] = f"{type(e).__name__}: {e}"
        settings.direction_mode = 'TANGENT'
        if "capture" in walkers:
            try:
                report["cost"] = sampling_cost(addon, harness, walkers["capture"], log)
            except Exception as e:  # noqa: BLE001
                report["errors"]["cost"] = f"{type(e).__name__}: {e}"
            if render:
                try:
                    report["preview"] = render_side_views(addon, walkers["capture"], output, render_preview)
                except Exception as e:  # noqa: BLE001
                    report["preview"] = dict(error=f"{type(e).__name__}: {e}")
                log(f"  side view: {report['preview'].get('sheet') or report['preview']}")
        for w in walkers.values():
            bpy.data.objects.remove(w["path"])
    finally:
        settings.direction_mode, settings.target, settings.path = saved[:3]
        settings.ground_object, settings.ground_collection = saved[3:]
    (pathlib.Path(output) / TABLE).write_text("\n".join(report_lines(report)) + "\n")
    return report


def report_lines(report):
    """The ground section of report.md (and output/TABLE) as markdown lines."""
    if not report:
        return []
    if "error" in report:
        return ["## Walking on the ground (issue 26)", "", f"Not measured: {report['error']}"]
    g = grounds
    lines = ["## Walking on the ground (issue 26)", "",
             f"benchmarks/bench_ground.py: an {report.get('walk_m', g.WALK_M):.0f} m walk at "
             f"{report.get('walk_speed_m_s', g.WALK_SPEED_M_S)} m/s across each test ground of devkit/grounds.py, "
             "baked through the operator, read back in world space, the surface under the feet raycast. Contact: the "
             "lower of toe tip and heel above the surface on planted frames (the rig's sole: less its standing "
             "height), median / 95th pct; penetration: the deepest leg joint or toe tip below the surface at any "
             "frame; hips: the largest vertical acceleration against the same rig's flat bake (same facing). "
             f"Limits: {100 * g.PLANTED_MEDIAN_M:.0f} / {100 * g.PLANTED_P95_M:.0f} cm, "
             f"{1000 * g.PENETRATION_MAX_M:.0f} mm, {g.HIPS_ACCEL_RATIO_MAX}x.", "",
             "| Rig | Facing | Ground | Contact median (cm) | Contact 95th (cm) | Penetration (mm) "
             "| Hips accel vs flat | Hips rise (m) | Path error mean / max (m) | Within limits |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in report.get("rows", []):
        ok = (r["contact_median_m"] <= g.PLANTED_MEDIAN_M and r["contact_p95_m"] <= g.PLANTED_P95_M
              and r["penetration_m"] <= g.PENETRATION_MAX_M and r["hips_accel_ratio"] <= g.HIPS_ACCEL_RATIO_MAX)
        lines.append(f"| {r['rig']} | {r['facing']} | {r['ground']} | {100 * r['contact_median_m']:.2f} | "
                     f"{100 * r['contact_p95_m']:.2f} | {1000 * r['penetration_m']:.1f} | "
                     f"{r['hips_accel_ratio']:.2f}x | {r['hips_rise_m']:+.2f} | "
                     f"{r['path_error_mean_m']:.3f} / {r['path_error_max_m']:.3f} | {'yes' if ok else 'NO'} |")
    cost = report.get("cost")
    if cost:
        within = "yes" if cost["ms_per_frame"] <= cost["limit_ms_per_frame"] else "NO"
        lines += ["", f"Ground sampling on a terrain of {cost['triangles']} triangles (the hill's shape, 14 x 6 m) "
                      f"under the same walk, capture rig, Path Tangent, best of {COST_REPEATS}: "
                      f"{cost['ground_ms']:.0f} ms for {cost['frames']} baked frames, "
                      f"**{cost['ms_per_frame']:.2f} ms per baked frame** (limit {cost['limit_ms_per_frame']} ms: "
                      f"{within}; the sampling is once per bake, so a longer walk costs less per frame); the whole "
                      f"bake {cost['bake_ms_per_frame']:.2f} ms per frame."]
    preview = report.get("preview") or {}
    if preview.get("sheet"):
        lines += ["", f"Side view of the stair climb and the hill walk ({preview['engine']}, "
                      f"{preview.get('seconds', 0):.0f} s): [{SHEET}]({SHEET})"]
    elif preview:
        lines += ["", f"Side view not rendered here: {preview.get('error') or preview.get('errors')}"]
    for what, error in report.get("errors", {}).items():
        lines.append(f"- {what} not measured: {error}")
    return lines


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", default="out/bench")
    parser.add_argument("--no-rigify", action="store_true", help="the capture rig only")
    parser.add_argument("--no-render", action="store_true")
    args = parser.parse_args(argv)
    output = pathlib.Path(args.output).resolve()
    output.mkdir(parents=True, exist_ok=True)
    from devkit import harness  # sets BLENDER_USER_RESOURCES before bpy loads
    from devkit import render_preview
    addon = harness.load_addon()
    db = harness.sample_scene(addon, grounds.FPS)
    target = harness.make_character()
    started = time.perf_counter()
    report = run(addon, harness, db, target, output, render_preview, rigs=("capture",) if args.no_rigify else RIGS,
                 render=not args.no_render)
    print(f"wrote {output / TABLE} in {time.perf_counter() - started:.0f} s")
    return report


if __name__ == "__main__":
    main()
