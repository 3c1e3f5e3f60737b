"""Bake the path suite through the operator, read the result back from Blender and
measure it against the quality goals (goals.py, shared with tests/blender/test_bake.py);
time the bake per frame and per stage.

Used by run_all.py; runs on its own too (TANGENT, and PACE when its network loads):

    python benchmarks/bench_bake.py [--json out.json] [--paths straight_walk s_curve]

Per path and facing mode, bakes of the same (deterministic) motion, each from the
target's own action:
1. recorded: one bake of the scene's BakeRequest with record=True and no action written
   (harness.bake): the matcher keeps every search's query and every future trajectory
   (BakeResult.simulation.queries / .futures), for the search benchmark and the figures.
2. timed, `timing_repeats` times: bpy.ops.motion_matching.bake(), wall time around the
   operator call; the best over the keyed frames is the ms per frame (other processes
   share the CPUs). The split per stage is that bake's own BakeResult.timings_s
   (bridge.bake.result_for(action name)); what the operator does beyond the bake is the rest.
The first bake of the session (search index build, pace network load) is a warm-up,
reported apart. Quality comes from reading the last operator bake's action back with
frame_set (harness.read_back), measured against the path as baked (BakeResult.path).
"""

import argparse
import json
import pathlib
import time

BENCH_DIR = pathlib.Path(__file__).resolve().parent

import numpy as np  # noqa: E402

from devkit import goals  # noqa: E402
from devkit import path_suite  # noqa: E402

FPS = goals.FPS
STAGES = ("prepare", "simulate", "pose", "foot_locking", "figures", "write")   # BakeResult.timings_s


# ---------------------------------------------------------------------------------------
# Measuring the read-back motion

def body_heading(heads, roles):
    across = heads[:, roles["right_thigh"], :2] - heads[:, roles["left_thigh"], :2]
    return np.arctan2(across[:, 0], -across[:, 1])


def read_back(target, action, db):
    """World heads (T, B, 3) in the database's bone order and toe tips (T, 2, 3) of the
    baked action (harness.read_back)."""
    from devkit import harness
    toes = [db.bone_names[db.roles[side]] for side in ("left_toe", "right_toe")]
    return harness.read_back(target, action, db.bone_names, toes)


def source_sliding(addon, db, target):
    """The toe-tip sliding measure on the source clips themselves (no mirrors): per clip,
    then the mean over clips (as tests/blender/test_bake.py), and over all frames pooled."""
    core = addon.core
    skeleton = addon.bridge.target.target_skeleton(target, db)
    values, weights = [], []
    for c in np.flatnonzero(~db.clip_mirrored):
        rows = np.arange(db.clip_starts[c], db.clip_starts[c + 1])
        grot, gpos = core.output.clip_world_pose(db, c, skeleton)
        toes = skeleton.tails(grot, gpos)[:, [db.roles["left_toe"], db.roles["right_toe"]]]
        values.append(core.metrics.foot_sliding(toes, db.fps))
        weights.append(len(rows))
    source_rows = ~db.clip_mirrored[db.clip_index]
    planted = np.asarray(db.contacts, dtype=bool) & source_rows[:, None]
    return dict(clip_mean_m_s=float(np.mean(values)), frame_weighted_m_s=float(np.average(values, weights=weights)),
                clip_min_m_s=float(np.min(values)), clip_max_m_s=float(np.max(values)),
                planted_toe_height_median_m=float(np.median(db.toe_height[planted])),
                planted_toe_below_H_fraction=float(np.mean(db.toe_height[planted] < core.metrics.SLIDE_HEIGHT_M)),
                planted_toe_speed_mean_m_s=float(np.mean(db.toe_speed[planted])))


def to_start_frame(points, start, heading):
    """World ground points (N, 2) in the character's start frame (origin, facing +X)."""
    c, s = np.cos(heading), np.sin(heading)
    d = np.asarray(points, dtype=np.float64)[..., :2] - np.asarray(start)[:2]
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def footprints(tips, contacts):
    """Per side, the mean toe-tip ground position (M, 2) of each contact run."""
    out = []
    for k in range(tips.shape[1]):
        c = np.asarray(contacts[:, k], dtype=bool)
        edges = np.flatnonzero(np.diff(np.r_[0, c.astype(int), 0]))
        runs = edges.reshape(-1, 2)
        out.append(np.array([tips[a:b, k, :2].mean(0) for a, b in runs]).reshape(-1, 2))
    return out


def quality(addon, name, result, heads, tips, db):
    """The quality figures of the read-back motion (heads, tips) of the bake `result`,
    against the path as baked (result.path)."""
    metrics = addon.core.metrics
    path, sim = result.path, result.simulation
    roles = db.roles
    hips = heads[:, roles["hips"]]
    count = len(hips)
    skip_s = goals.skip_s(name)
    skip = min(int(skip_s * FPS), count - 1)
    error = metrics.distance_to_polyline(hips[:, :2], path.points)
    progress = np.asarray(sim.path_s, dtype=np.float64)[:count]
    if len(progress) < count:  # resampled to another rate: nearest points instead
        from devkit import harness
        progress = harness.progress_along(addon, path, hips[:, :2])
    moving = (np.arange(count) >= FPS) & (progress < path.length - 1.5)
    speed = metrics.smoothed_speed(hips[:, :2], FPS)
    drawn = path.speed_at(progress)
    heading = body_heading(heads, roles)
    facing = metrics.facing_error_deg(heading, path.tangent_at(progress))
    # Planted toes (the database's contact labels of the frames played): how high they stand
    # and how fast they move. The height-weighted sliding measure ignores toes above
    # SLIDE_HEIGHT_M, so a bake whose planted toes float would look slide-free; these show it.
    contacts = np.asarray(db.contacts[np.asarray(sim.rows)[:count]], dtype=bool)
    toe_speed = np.linalg.norm(np.gradient(tips[..., :2], axis=0) * FPS, axis=-1)
    planted_h = tips[..., 2][contacts]
    return dict(
        planted_toe_height_median_m=float(np.median(planted_h)) if planted_h.size else None,
        planted_toe_below_H_fraction=float(np.mean(planted_h < metrics.SLIDE_HEIGHT_M)) if planted_h.size else None,
        planted_toe_speed_mean_m_s=float(np.mean(toe_speed[contacts])) if contacts.any() else None,
        frames=int(count), duration_s=(count - 1) / FPS, skip_s=skip_s,
        path_error_mean_m=float(error[skip:].mean()), path_error_max_m=float(error[skip:].max()),
        end_distance_m=float(np.linalg.norm(hips[-1, :2] - path.points[-1])),
        speed_mean_m_s=float(speed[moving].mean()) if moving.any() else 0.0,
        drawn_speed_mean_m_s=float(drawn[moving].mean()) if moving.any() else 0.0,
        speed_ratio=float(speed[moving].mean() / drawn[moving].mean()) if moving.any() else 0.0,
        foot_sliding_m_s=metrics.foot_sliding(tips, FPS),
        max_joint_acceleration_m_s2=metrics.max_joint_acceleration(heads, roles["hips"], FPS),
        facing_error_mean_deg=float(facing[moving].mean()) if moving.any() else 0.0,
        transitions_per_s=float(result.figures["transitions_per_s"]),
    )


# ---------------------------------------------------------------------------------------
# Baking

def cache_dir(addon):
    return addon.preferences.usable_cache_directory()[0]


def pace_status(addon, db):
    """(available, message): whether a PACE bake can get its network ('trained' or
    'shipped', with the warning a bake would give), or why not."""
    try:
        _, source, warning = addon.bridge.pace.network_for(db, cache_dir(addon))
    except addon.core.errors.MotionMatchingError as e:   # a missing or unusable network: TANGENT only
        return False, f"{type(e).__name__}: {e}"
    return True, source + (f"; {warning}" if warning else "")


def operator_bake(addon, target):
    """One operator bake of the scene's settings; (action, operator seconds, BakeResult)."""
    import bpy
    t0 = time.perf_counter()
    status = bpy.ops.motion_matching.bake()
    seconds = time.perf_counter() - t0
    if status != {'FINISHED'}:
        raise RuntimeError(f"bake returned {status}")
    action = target.animation_data.action
    return action, seconds, addon.bridge.bake.result_for(action.name)


def restore_action(target, action, slot):
    ad = target.animation_data_create()
    ad.action = action
    if action is not None and slot is not None:
        ad.action_slot = slot


def bake_path(addon, db, target, name, mode, trajectory_mode='BLEND', source_m_s=None, keep_action=False,
              timing_repeats=5):
    """Bake suite path `name` with direction_mode `mode`: timings, quality, data for plots.

    All bakes start from the target's own action (restored before each), so they produce
    the same motion; the baked actions are removed unless keep_action (then the last
    operator bake's action stays assigned)."""
    import bpy
    from devkit import harness
    settings = bpy.context.scene.motion_matching
    ad = target.animation_data_create()
    original, original_slot = ad.action, ad.action_slot
    settings.direction_mode = mode
    settings.trajectory_mode = trajectory_mode
    try:
        harness.suite_path(addon, name, target)
        recorded = harness.bake(addon, record=True, write_action=False)
        runs = []
        for k in range(max(1, timing_repeats)):
            action, seconds, result = operator_bake(addon, target)
            runs.append((seconds, result))
            if k < timing_repeats - 1:
                restore_action(target, original, original_slot)
                bpy.data.actions.remove(action)
        heads, tips = read_back(target, action, db)
        if not keep_action:
            restore_action(target, original, original_slot)
            bpy.data.actions.remove(action)
    finally:
        settings.trajectory_mode = 'BLEND'
    seconds, fastest = min(runs, key=lambda r: r[0])
    sim, path = result.simulation, result.path
    q = quality(addon, name, result, heads, tips, db)
    frames = int(fastest.figures["keyed_frames"])
    split = {k: float(fastest.timings_s.get(k, 0.0)) for k in STAGES}
    split["operator_other"] = seconds - float(fastest.timings_s["total"])
    ms = 1000.0 * seconds / frames
    contacts = db.contacts[sim.rows]
    record = dict(
        path=name, mode=mode, trajectory_mode=trajectory_mode, quality=q,
        operator_s=seconds, operator_s_all=[s for s, _ in runs], ms_per_frame=ms, frames_per_s=frames / seconds,
        keyed_frames=frames, split_s=split, split_ms_per_frame={k: 1000.0 * v / frames for k, v in split.items()},
        searches=int(sim.search_count), transitions=len(sim.transitions), arrived=bool(sim.arrived),
        capped=bool(sim.capped), stall_recoveries=int(sim.stall_recoveries),
        query_count=len(recorded.simulation.queries),
        recorded_matches_operator=bool(np.array_equal(recorded.simulation.rows, sim.rows)),
        warnings=list(result.warnings), network_source=result.network_source,
        failures=goals.misses(name, q, ms, source_m_s) if source_m_s is not None else None,
    )
    data = dict(path_points=path.points, hips=heads[:, db.roles["hips"]], tips=tips, contacts=contacts,
                footprints=footprints(tips, contacts), futures=recorded.simulation.futures,
                heading=body_heading(heads, db.roles), path_s=np.asarray(sim.path_s),
                tangent=path.tangent_at(np.asarray(sim.path_s)), queries=recorded.simulation.queries,
                start=np.array(sim.root_position[0]), start_heading=float(sim.root_heading[0]))
    return record, data


def run_suite(addon, db, target, modes=("TANGENT", "PACE"), paths=None, log=print, timing_repeats=5):
    """Records (list) and plot data {(mode, path): data} of the whole suite."""
    import bpy
    from devkit import harness
    paths = list(paths or path_suite.SUITE)
    source = source_sliding(addon, db, target)
    pace_ok, pace_message = pace_status(addon, db)
    modes = [m for m in modes if m != "PACE" or pace_ok]
    # Warm-up: the first bake builds the search index (and loads the pace network).
    warm = {}
    ad = target.animation_data_create()
    original, original_slot = ad.action, ad.action_slot
    for mode in modes:
        bpy.context.scene.motion_matching.direction_mode = mode
        harness.suite_path(addon, paths[0], target)
        action, seconds, result = operator_bake(addon, target)
        warm[mode] = dict(seconds=seconds, frames=int(result.figures["keyed_frames"]),
                          timings_s=dict(result.timings_s))
        restore_action(target, original, original_slot)
        bpy.data.actions.remove(action)
    records, data = [], {}
    for mode in modes:
        for name in paths:
            record, d = bake_path(addon, db, target, name, mode, source_m_s=source["clip_mean_m_s"],
                                  timing_repeats=timing_repeats)
            records.append(record)
            data[(mode, name)] = d
            q = record["quality"]
            log(f"  {mode:7s} {name:15s} {record['keyed_frames']:4d} frames {record['ms_per_frame']:5.2f} ms/frame "
                f"path {q['path_error_mean_m']:.3f}/{q['path_error_max_m']:.3f} m  end {q['end_distance_m']:.2f} m  "
                f"speed x{q['speed_ratio']:.2f}  slide {q['foot_sliding_m_s']:.3f}  acc "
                f"{q['max_joint_acceleration_m_s2']:.0f}  facing {q['facing_error_mean_deg']:.1f} deg  "
                f"{', '.join(record['failures']) or 'ok'}")
    return dict(records=records, source_sliding=source, pace_available=pace_ok, pace_message=pace_message,
                modes=modes, warm_up=warm), data


def rejoin_comparison(addon, db, target, log=print, timing_repeats=1):
    """The off-path start baked with the future trajectory DIRECT and BLEND (TANGENT
    facing): records and plot data per trajectory mode (the paper's Fig. 3 on a bake)."""
    out, data = {}, {}
    for tm in ("DIRECT", "BLEND"):
        record, d = bake_path(addon, db, target, "off_path_start", "TANGENT", trajectory_mode=tm,
                              timing_repeats=timing_repeats)
        hips, pts = d["hips"], d["path_points"]
        error = addon.core.metrics.distance_to_polyline(hips[:, :2], pts)
        within = np.flatnonzero(error <= goals.REJOIN_M)
        record["rejoin_s"] = float(within[0] / FPS) if len(within) else None
        record["start_offset_m"] = float(error[0])
        # In the character's start frame the path runs along y = +offset: how far past it
        # the hips swing while rejoining.
        local = to_start_frame(hips[:, :2], d["start"], d["start_heading"])
        path_y = float(np.median(to_start_frame(pts, d["start"], d["start_heading"])[:, 1]))
        record["overshoot_m"] = float(max(0.0, np.max(local[:, 1] - path_y)))
        out[tm], data[tm] = record, d
        q = record["quality"]
        log(f"  off_path_start {tm:6s}: rejoined (within {goals.REJOIN_M:g} m) after {record['rejoin_s']} s, "
            f"path error after {q['skip_s']:g} s {q['path_error_mean_m']:.3f}/{q['path_error_max_m']:.3f} m, "
            f"facing {q['facing_error_mean_deg']:.1f} deg")
    return out, data


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="write the records to this file")
    parser.add_argument("--paths", nargs="+", default=None)
    parser.add_argument("--modes", nargs="+", default=["TANGENT", "PACE"])
    args = parser.parse_args(argv)
    import bpy
    from devkit import harness
    addon = harness.load_addon()
    harness.import_database_scene()
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = FPS, 1.0
    target = harness.make_character()
    db = harness.database(addon)
    suite, _ = run_suite(addon, db, target, args.modes, args.paths)
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(suite, indent=2))


if __name__ == "__main__":
    main()
