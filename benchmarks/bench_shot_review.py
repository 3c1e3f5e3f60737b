"""Shot review for `make bench` (issue 17): the five figures of devkit/shot_review.py for
every path of path_suite.SHOT_REVIEW (the suite and the harder paths), each beside the
source mocap's; a figure (knee angle around heel strikes and toe heights during a stop, with
the foot lock as it was before issue 17 and as it is); a contact sheet of a walking corner.

Every bake is an operator bake read back from Blender (frame_set), TANGENT facing, 30 Hz.
"""

import pathlib

import numpy as np


from devkit import path_suite  # noqa: E402
from devkit import shot_review  # noqa: E402

CORNER_PATH = "zigzag"


# The foot lock as before issue 17 (core.footlock.FootLockSettings): hard reach clamp, no
# blend-in, no smoothing of the correction, no hips drop, each clip's own floor (no
# standing clip: no floor re-base), no body move, no heel raise.
OLD_FOOT_LOCK = dict(soft_reach_m=0.0, lock_blend_in_s=0.0, offset_smoothing_frames=0.0,
                     height_correction_smoothing_frames=0.0, hips_drop_max_m=0.0, stand_clip_fraction=2.0,
                     hips_shift_max_m=0.0, heel_raise_max_deg=0.0)


def old_lock_bake(addon, harness, db, target, name):
    """(heads, tips, rows, BakeResult) of `name` as operator_bake's, with the feet locked as
    before issue 17 (OLD_FOOT_LOCK): the bake without foot locking (harness.bake, its action
    written as the operator writes one: the next bake starts from it), locked by
    core.footlock.lock_feet; world heads of db.bone_names and toe tips (the figure's
    'before'). The character is the capture's rig at scale 1 and the scene at the
    database's rate, so these are the frames an operator bake would key."""
    import bpy
    position, heading = harness.character_start(addon, target)
    points, times = path_suite.SHOT_REVIEW[name]()
    harness.make_path(addon, path_suite.place(points, position, heading), times)
    result = harness.bake(addon, facing='TANGENT', use_foot_locking=False)
    assert tuple(target.scale) == (1.0, 1.0, 1.0) and bpy.context.scene.render.fps == db.fps
    skeleton = addon.bridge.target.target_skeleton(target, db)
    settings = addon.core.footlock.FootLockSettings(**OLD_FOOT_LOCK)
    locked = addon.core.footlock.lock_feet(db, result.baked, skeleton, np.array(target.matrix_world),
                                           settings=settings)
    toes = [db.roles[s] for s in ("left_toe", "right_toe")]
    tips = np.stack([skeleton.tail(t, locked.world_rotations[:, t], locked.world_positions[:, t]) for t in toes],
                    axis=1)
    return locked.world_positions, tips, result.simulation.rows, result


def operator_bake(addon, harness, db, target, name):
    """(heads, tips, rows, BakeResult) of an operator bake of `name`, read back."""
    import bpy
    position, heading = harness.character_start(addon, target)
    points, times = path_suite.SHOT_REVIEW[name]()
    harness.make_path(addon, path_suite.place(points, position, heading), times)
    settings = bpy.context.scene.motion_matching
    settings.direction_mode = 'TANGENT'
    assert bpy.ops.motion_matching.bake() == {'FINISHED'}
    action = target.animation_data.action
    result = addon.bridge.bake.result_for(action.name)
    toes = [db.bone_names[db.roles[s]] for s in ("left_toe", "right_toe")]
    heads, tips = harness.read_back(target, action, db.bone_names, toes)
    return heads, tips, result.simulation.rows, result


def run(addon, harness, db, target, output, render_preview=None, log=print):
    """{'source': ..., 'rows': [...], 'figure': file name, 'sheet': ...} of this run."""
    fps = db.fps
    skeleton = addon.bridge.target.target_skeleton(target, db)
    source = shot_review.review_source(db, skeleton, addon.core.output)
    out = dict(source=source, rows=[])
    keep = {}
    for name in path_suite.SHOT_REVIEW:
        heads, tips, rows, result = operator_bake(addon, harness, db, target, name)
        r = shot_review.review(db, heads, tips, rows, fps)
        r.update(path=name, replays_in_a_row=shot_review.replays_in_a_row(db, rows, fps),
                 reach_limited_frames=shot_review.reach_limited_frames(heads, db.roles, shot_review.knee_bones(db),
                                                                      addon.core.ik.REACH_MARGIN_M),
                 path_error_mean_m=result.figures["path_error_mean_m"])
        out["rows"].append(r)
        log(f"  {name:15s} knee {r['knee_jerk_deg_s2']:6.0f} drift {r['plant_drift_m']:.3f} "
            f"repeat {r['longest_repeat_s']:.2f} s run frames {r['run_frames']}")
        if name in ("straight_walk", "stop_and_go", CORNER_PATH):
            keep[name] = (heads, tips, rows, result)
    # Before (the old lock) for the figure.
    before = {}
    for name in ("straight_walk", "stop_and_go"):
        before[name] = old_lock_bake(addon, harness, db, target, name)
    try:
        out["figure"] = figure(db, output / "shot_review.png", before, keep, source)
    except Exception as e:  # noqa: BLE001  (the report says what failed)
        out["figure_error"] = f"{type(e).__name__}: {e}"
    if render_preview is not None:
        try:
            out["sheet"] = corner_sheet(addon, harness, db, target, output / "corner_preview", render_preview)
        except Exception as e:  # noqa: BLE001
            out["sheet_error"] = f"{type(e).__name__}: {e}"
    return out


def figure(db, out_path, before, after, source):
    import figures
    plt = figures.plt
    fps = db.fps
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.2))
    ax = axes[0]
    knees = shot_review.knee_bones(db)
    for label, data, style in (("before (hard clamp, no blend)", before["straight_walk"], dict(color="tab:orange")),
                               ("after (soft reach, blended lock)", after["straight_walk"], dict(color="tab:blue"))):
        heads, tips, rows, _ = data
        angle = shot_review.knee_angles_deg(heads, db.roles, knees)[:, 0]
        strikes = shot_review.runs(db.contacts[rows][:, 0])[:, 0]
        strikes = strikes[(strikes > 15) & (strikes < len(rows) - 15)][:3]
        if len(strikes):
            a, b = max(0, strikes[0] - 15), min(len(rows), strikes[-1] + 15)
        else:
            a, b = 30, min(len(rows), 120)
        t = np.arange(a, b) / fps
        ax.plot(t, angle[a:b], label=label, **style)
        for s in strikes:
            ax.axvline(s / fps, color=style["color"], lw=0.6, ls=":")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("left knee angle (deg, 180 = straight)")
    ax.set_title("Knee angle around heel strikes (dotted), straight walk")
    ax.legend(fontsize=8)
    ax = axes[1]
    for label, data, color in (("before", before["stop_and_go"], "tab:orange"),
                               ("after", after["stop_and_go"], "tab:blue")):
        heads, tips, rows, _ = data
        t = np.arange(len(rows)) / fps
        stand = shot_review.standing_mask(heads[:, db.roles["hips"]], fps)
        ax.plot(t, 100 * tips[:, 0, 2], color=color, lw=1.0, label=f"left toe tip, {label}")
        ax.plot(t, 100 * tips[:, 1, 2], color=color, lw=1.0, ls="--", label=f"right toe tip, {label}")
        if stand.any():
            ax.fill_between(t, 0, 10, where=stand, color=color, alpha=0.08)
    if source["standing_height_m"] is not None:
        ax.axhline(100 * source["standing_height_m"], color="k", lw=0.8, label="captured stand (source)")
    ax.set_ylim(-0.5, 8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("toe tip height (cm)")
    ax.set_title("Toe heights, stop-and-go (shaded: standing)")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(out_path, dpi=figures.DPI)
    plt.close(fig)
    return pathlib.Path(out_path).name


def corner_sheet(addon, harness, db, target, out_dir, render_preview):
    """A Workbench contact sheet of the first corner of the zigzag walk."""
    import bpy
    heads, tips, rows, result = operator_bake(addon, harness, db, target, CORNER_PATH)
    path = result.path
    sim = result.simulation
    tangent = path.tangent_at(np.asarray(sim.path_s))
    turn = np.abs(np.diff(np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0]))))
    corner = int(np.argmax(turn > 0.05)) if (turn > 0.05).any() else len(rows) // 2
    a, b = max(0, corner - 30), min(len(rows), corner + 40)
    hips = heads[:, db.roles["hips"]]
    across = heads[:, db.roles["right_thigh"], :2] - heads[:, db.roles["left_thigh"], :2]
    heading = np.arctan2(across[:, 0], -across[:, 1])
    data = dict(path_points=path.points, hips=hips[a:b], heading=heading[a:b])
    start = bpy.context.scene.motion_matching.frame_start
    pv = render_preview.render_preview(target, data, out_dir, start + a, columns=6,
                                       title=f"{CORNER_PATH}: the first walking corner (frames {start + a}-"
                                             f"{start + b - 1}), side and top cameras", engines=('BLENDER_WORKBENCH',))
    return dict(engine=pv.get("engine"), frames=pv.get("frames"), errors=pv.get("errors"),
                sheet=str(pathlib.Path(out_dir).name + "/preview_sheet.png") if pv.get("sheet") else None)


def _cm(v):
    return "-" if v is None else f"{100 * v:.1f}"


def report_lines(section):
    """The report's 'Shot review' section (only what this run measured)."""
    lines = ["## Shot review (issue 17)", ""]
    if not section or "rows" not in section:
        lines.append(f"Not measured: {(section or {}).get('error', 'not run')}")
        return lines
    src = section["source"]
    gait_names = {0: "stand", 1: "walk", 2: "run"}
    lines += ["Operator bakes read back from Blender (TANGENT facing, 30 Hz), each figure beside the source "
              "mocap's measured the same way (non-mirrored clips, as captured): knee jerk = 99th percentile of "
              "knee-angle acceleration over the frames of the bake's gait, against the source clips' frames of "
              "that gait; plant drift = largest travel of a toe tip during a plant flagged in the database "
              "(source: largest over the clips of that gait); standing height = mean toe tip height while the "
              "hips stand still (source: the standing clips); longest repeat = longest stretch where the pose "
              "repeats an earlier one within 4 mm (source: longest within any clip); hips dip = median minus "
              "lowest hips height while walking (source: largest over the walking clips).", "",
              "| Path | Gait | Knee jerk (deg/s^2) / source | Largest plant drift (m) / source | "
              "Standing height (cm) / source | Longest repeat (s) / source | Same second in a row | "
              "Hips dip (m) / source walks | Run frames | Frames at the reach limit |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for r in section["rows"]:
        g = r["gait"]
        jerk_src = src["knee_jerk_deg_s2"].get(g) or src["knee_jerk_deg_s2"].get(str(g))
        drift_src = (src["plant_drift_m"].get(g) if g in src["plant_drift_m"] else src["plant_drift_m"].get(str(g)))
        dip_src = src["hips_dip_m"].get(1, src["hips_dip_m"].get("1"))
        lines.append(
            f"| {r['path']} | {gait_names.get(g, g)} | {r['knee_jerk_deg_s2']:.0f} / "
            f"{jerk_src:.0f} ({r['knee_jerk_deg_s2'] / jerk_src:.2f}x) | "
            f"{r['plant_drift_m']:.3f} / {drift_src or 0:.3f} | "
            f"{_cm(r['standing_height_m'])} / {_cm(src['standing_height_m'])} | "
            f"{r['longest_repeat_s']:.2f} / {src['longest_repeat_s']:.2f} | {r['replays_in_a_row']} | "
            f"{'-' if r['hips_dip_m'] is None else format(r['hips_dip_m'], '.3f')}"
            f" / {dip_src:.3f} | {r['run_frames']} | {r['reach_limited_frames']} |")
    if section.get("figure"):
        lines += ["", f"Knee angle around heel strikes and toe heights during a stop, before (the foot lock as it "
                      f"was: hard reach clamp, no blending, each clip's own floor) and after: "
                      f"[{section['figure']}]({section['figure']})"]
    elif section.get("figure_error"):
        lines += ["", f"Figure failed: {section['figure_error']}"]
    sheet = section.get("sheet") or {}
    if sheet.get("sheet"):
        lines += ["", f"A walking corner ({CORNER_PATH}), rendered headless with {sheet['engine']}: "
                      f"[{sheet['sheet']}]({sheet['sheet']})"]
    elif section.get("sheet_error") or sheet.get("errors"):
        lines += ["", f"Corner contact sheet failed: {section.get('sheet_error') or sheet.get('errors')}"]
    lines.append("")
    return lines
