"""Directing for `make bench` (issue 18): what the marks ask for against what the bake does,
as a table (target, measured, limit), and a top-down figure of a directed path with its marks.

Every bake goes through the bake operator on the sample scene (straight paths in front of
the character, Constant speed; the drawn pauses at Drawn speed); the timing figures are
the matched root's and the keyed hips' (after foot locking's body move, their own row), the
others are read back from Blender.

    python benchmarks/bench_directing.py [--output out/bench]      # this section alone
"""

import pathlib
import time

import numpy as np


from devkit import goals  # noqa: E402
from devkit import path_suite  # noqa: E402
from devkit.directing import (PAUSE_JOIN_S, STILL_M_S, car_beside, continuation, keys_before,  # noqa: E402,F401
                              longest_stand, operator_bake, retime, straight)

TIMING_MARKS_S = {3.0: 59 / 24, 7.0: 129 / 24, 11.0: 199 / 24}   # metres along a 14 m path -> seconds after Frame Start
                                                                  # (tests/blender/test_directing.py's, at 24 fps)
FIGURE = "directing_topdown.png"


DRAWN_PAUSES_S = (1.0, 2.0, 4.0)


def pause_stand(addon, harness, db, target, pause_s):
    """(seconds standing, largest joint acceleration relative to the hips within
    PAUSE_JOIN_S of the stand, m/s^2) of an operator bake of a walk drawn with a pause of
    pause_s seconds in its stroke (path_suite.paused; Drawn speed), read back."""
    import bpy
    settings = bpy.context.scene.motion_matching
    saved = settings.speed_mode
    settings.speed_mode = 'DRAWN'
    try:
        position, heading = harness.character_start(addon, target)
        points, times = path_suite.paused(pause_s)
        harness.make_path(addon, path_suite.place(points, position, heading), times, "Paused Path")
        ad = target.animation_data
        action, slot = ad.action, ad.action_slot
        assert bpy.ops.motion_matching.bake() == {'FINISHED'}
        baked = ad.action
        heads, _ = harness.read_back(target, baked, db.bone_names, [])
        ad.action, ad.action_slot = action, slot
    finally:
        settings.speed_mode = saved
    fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
    hips = db.roles["hips"]
    stood_s, first, last = longest_stand(heads[:, hips, :2], fps)
    join = heads[max(first - int(PAUSE_JOIN_S * fps), 0):last + int(PAUSE_JOIN_S * fps)]
    return stood_s, addon.core.metrics.max_joint_acceleration(join, hips, fps)


def drawn_pause_rows(addon, harness, db, target):
    """Rows (target, measured, limit, op): per drawn pause (DRAWN_PAUSES_S) the seconds it
    stands (at least half the pause), and the worst join's acceleration."""
    rows, joins = [], []
    for pause_s in DRAWN_PAUSES_S:
        stood_s, join = pause_stand(addon, harness, db, target, pause_s)
        rows.append((f"Drawn pauses: a {pause_s:g} s pause in the stroke, seconds standing", stood_s,
                     0.5 * pause_s, ">="))
        joins.append(join)
    rows.append(("Drawn pauses: max joint acceleration into and out of the stands (m/s^2, relative to the hips)",
                 max(joins), goals.MAX_JOINT_ACCELERATION_M_S2, "<="))
    return rows


def run(addon, harness, db, target, output, log=print):
    """{'rows': [(target, measured, limit, met)], 'figure': file name} of this run."""
    import bpy
    scene = bpy.context.scene
    settings = scene.motion_matching
    saved = (settings.speed_mode, settings.frame_start, settings.use_foot_locking)
    settings.speed_mode, settings.frame_start = 'CONSTANT', 1
    fps = scene.render.fps / scene.render.fps_base
    rows = []
    try:
        # 1. timing marks
        timing = {d: 1 + int(round(s * fps)) for d, s in TIMING_MARKS_S.items()}
        ob = straight(addon, harness, target, 14.0, [(d, dict(frame=f)) for d, f in timing.items()])
        hips, _, result = operator_bake(addon, harness, db, target)
        sim = result.simulation
        marks = addon.bridge.request.from_scene(scene).marks
        late = addon.core.marks.arrival_errors(sim.path_s, db.fps, marks, 1, fps, sim.root_position, result.path)
        keyed = max(np.linalg.norm(hips[f - 1] - result.path.position_at(d)) for d, f in timing.items())
        rows += [("Three timing marks: frames late (worst, matched root)", max(abs(e) for e, _ in late), 2.0, "<="),
                 ("Three timing marks: metres off at the frame (worst, matched root)", max(m for _, m in late), 0.2,
                  "<="),
                 ("Three timing marks: metres off at the frame (worst, keyed hips)", keyed, 0.2, "<=")]
        figure_data = dict(path=result.path.points, hips=hips, marks=[(result.path.position_at(d), f"f{f}")
                                                                       for d, f in timing.items()])
        log(f"  timing: {late}")
        # 2. a 2 s hold
        straight(addon, harness, target, 10.0, [(5.0, dict(hold=2.0))])
        hips, _, result = operator_bake(addon, harness, db, target)
        rows.append(("2 s hold: seconds under 0.3 m/s", longest_stand(hips, fps)[0], 1.5, ">="))
        # 3. a Run segment on a walking path
        straight(addon, harness, target, 16.0, [(8.0, dict(gait='RUN'))])
        hips, _, result = operator_bake(addon, harness, db, target)
        along = harness.progress_along(addon, result.path, hips)
        speed = np.linalg.norm(np.gradient(hips, axis=0), axis=1) * fps
        ratio = speed[(along > 9.5) & (along < 14.0)].mean() / speed[(along > 2.5) & (along < 7.5)].mean()
        rows.append(("Run segment speed / walk segment speed", ratio, 1.6, ">="))
        # 4. strafing past a facing target
        car = car_beside(addon, harness, target, "Bench Car")
        position, heading = harness.character_start(addon, target)
        try:
            straight(addon, harness, target, 10.0, [(1.0, dict(facing_mode='TARGET', facing_target=car))])
            hips, facing, result = operator_bake(addon, harness, db, target)
            sim = result.simulation
            frames = np.flatnonzero((sim.path_s >= 1.5) & (sim.path_s < 9.0))
            k = np.clip(np.round(frames / db.fps * fps).astype(int), 0, len(facing) - 1)
            to_car = np.asarray(car.location[:2]) - hips[k]
            error = np.degrees(np.abs(addon.core.features.wrap_angle(np.arctan2(to_car[:, 1], to_car[:, 0]) - facing[k])))
            rows.append(("Facing target while strafing: mean error (deg)", float(error.mean()), 20.0, "<="))
            figure_data["strafe"] = dict(path=result.path.points, hips=hips, facing=facing,
                                         car=np.asarray(car.location[:2]))
            rows.append(("Facing target while strafing: mean path error (m, keyed hips)",
                         float(result.figures["path_error_mean_m"]), goals.PATH_ERROR_MEAN_M, "<="))
            root_off = addon.core.metrics.distance_to_polyline(sim.root_position, result.path.points)[int(db.fps):]
            rows.append(("Facing target while strafing: mean path error (m, matched root)",
                         float(root_off.mean()), goals.PATH_ERROR_MEAN_M, "<="))
        finally:
            bpy.data.objects.remove(car)
        # 5. a live re-bake of a 10 s path, through the handler
        ob = straight(addon, harness, target, 14.0)
        ad = target.animation_data
        action, slot = ad.action, ad.action_slot
        settings.live = True
        try:
            bpy.context.view_layer.update()
            x = np.linspace(14.0, 14.5, 11)
            addon.bridge.paths.write_stroke(ob, path_suite.place(np.c_[x, np.zeros_like(x)], position, heading))
            bpy.context.view_layer.update()
            seconds = addon.bridge.live.status()[1]
        finally:
            settings.live = False
            live_action = ad.action
            ad.action, ad.action_slot = action, slot
            if live_action is not None and live_action != action and live_action.get(addon.bridge.live.LIVE_MARK):
                bpy.data.actions.remove(live_action)
        rows.append(("Live re-bake of a 10 s path (s, noisy)", float(seconds or np.nan), 0.5, "<="))
        # 6. continuing a walk at Frame Start 40 (foot locking on)
        join, own, _ = continuation(addon, harness, db, target)
        rows.append(("Continuing a walk: max joint acceleration across the join (m/s^2, relative to "
                     "the hips; limit: the walk's own)", join, round(own, 1), "<="))
        # 7. pauses drawn into a timed stroke (Drawn speed)
        rows += drawn_pause_rows(addon, harness, db, target)
    finally:
        settings.speed_mode, settings.frame_start, settings.use_foot_locking = saved
    out = dict(rows=[(t, float(m), float(limit), op, bool(m <= limit if op == "<=" else m >= limit))
                     for t, m, limit, op in rows])
    out["figure"] = figure(figure_data, pathlib.Path(output) / FIGURE)
    return out


def figure(data, path):
    """Top-down plot: the path, the keyed hips, the timing marks with their frames; the strafe."""
    import figures
    plt = figures.plt
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    ax = axes[0]
    ax.plot(*data["path"].T, color="tab:orange", lw=3, label="path")
    ax.plot(*data["hips"].T, color="tab:blue", lw=1.2, label="baked hips")
    for xy, text in data["marks"]:
        ax.plot(*xy, "o", color="gold", mec="k", ms=9)
        ax.annotate(text, xy, textcoords="offset points", xytext=(6, 6))
    ax.set_title("Three timing marks (frame numbers)")
    ax.set_aspect("equal")
    ax.legend(loc="best")
    if "strafe" in data:
        ax = axes[1]
        s = data["strafe"]
        ax.plot(*s["path"].T, color="tab:orange", lw=3, label="path")
        ax.plot(*s["hips"].T, color="tab:blue", lw=1.2, label="baked hips")
        step = max(1, len(s["hips"]) // 30)
        ax.quiver(s["hips"][::step, 0], s["hips"][::step, 1], np.cos(s["facing"][::step]),
                  np.sin(s["facing"][::step]), angles="xy", scale=12, width=0.004, color="tab:green", label="facing")
        ax.plot(*s["car"], "s", color="tab:red", ms=10, label="facing target")
        ax.set_title("Facing a target while walking past it")
        ax.set_aspect("equal")
        ax.legend(loc="best")
    fig.tight_layout()
    figures.save(fig, path, dpi=110)
    return path.name


def report_lines(section):
    """The report's 'Directing' section (only what this run measured)."""
    lines = ["## Directing (issue 18)", ""]
    if not section or "rows" not in section:
        lines.append(f"Not measured: {(section or {}).get('error', 'not run')}")
        return lines
    lines += ["Operator bakes along straight paths with marks (Constant speed; the drawn pauses at Drawn speed); "
              "timing on the matched root, the rest read back from Blender. Timings are noisy on a shared machine.", "",
              "| Target | Measured | Limit | Met |", "|---|---|---|---|"]
    for target, measured, limit, op, met in section["rows"]:
        lines.append(f"| {target} | {measured:.2f} | {op} {limit:g} | {'yes' if met else 'no'} |")
    if section.get("figure"):
        lines += ["", f"![directed path]({section['figure']})"]
    return lines


if __name__ == "__main__":
    import argparse
    from devkit import harness as dev_harness
    parser = argparse.ArgumentParser()
    parser.add_argument("--output", default="out/bench")
    args = parser.parse_args()
    pathlib.Path(args.output).mkdir(parents=True, exist_ok=True)
    module = dev_harness.load_addon()
    database = dev_harness.sample_scene(module, 30)
    character = dev_harness.make_character()
    started = time.perf_counter()
    section = run(module, dev_harness, database, character, args.output)
    print("\n".join(report_lines(section)))
    print(f"({time.perf_counter() - started:.0f} s)")
