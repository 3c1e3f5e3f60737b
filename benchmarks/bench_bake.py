"""Bake the path suite through the operator, read the result back from Blender and
measure it against the bake issue's quality bar; time the bake per frame and its parts.

Used by run_all.py; runs on its own too (TANGENT, and PACE when its network loads):

    python benchmarks/bench_bake.py [--json out.json] [--paths straight_walk s_curve]

Per path and facing mode, operator bakes of the same (deterministic) motion, each from
the target's own action:
1. instrumented: BakeJob.prepare / run_steps and the functions finish() calls
   (core.output.assemble, core.footlock.lock_feet, core.metrics.bake_metrics,
   bridge.action_writer.write_action) are wrapped with timers; the search index and the
   facing model are wrapped with recorders (the queries and future trajectories the
   matcher used, for the search benchmark and the paper's figures); the job is kept.
2. clean, five times: nothing patched; the best wall time over the keyed frames is the
   ms per frame (other processes share the CPUs).
The first bake of the session (search index build, pace network load) is a warm-up,
reported apart. Quality comes from reading the baked action back with frame_set
(world heads and toe tips of every bone), as the bake tests do.
"""

import argparse
import contextlib
import json
import pathlib
import sys
import time

BENCH_DIR = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(BENCH_DIR))

import numpy as np  # noqa: E402

import path_suite  # noqa: E402

FPS = 30
# The bake issue's bar, per path: (skip seconds before path errors count, max path error,
# mean facing error) -- the same as tests/blender/test_bake.py.
SKIP_S = {"off_path_start": 3.0}
MAX_ERROR_M = {"zigzag": 0.7}
MAX_FACING_DEG = {"zigzag": 30.0}
BAR = dict(path_error_mean_m=0.15, path_error_max_m=0.5, end_distance_m=0.75, speed_ratio_tolerance=0.2,
           max_joint_acceleration_mps2=150.0, facing_error_mean_deg=20.0, ms_per_frame=2.0)


# ---------------------------------------------------------------------------------------
# Instrumentation

class QueryRecorder:
    """Stands in for the bake's SearchIndex: records (normalised query, exclude ranges)."""

    def __init__(self, index):
        self.index = index
        self.queries = []

    def nearest(self, query, exclude=()):
        self.queries.append((np.array(query, dtype=np.float32, copy=True),
                             tuple(tuple(int(v) for v in r) for r in exclude)))
        return self.index.nearest(query, exclude)

    def __getattr__(self, name):
        return getattr(self.index, name)


class FacingRecorder:
    """Wraps a facing model (None: the path tangent) and records every future trajectory
    the matcher asked for: the frame, the character's state, the future's positions, its
    tangent directions and the facing the model returned."""

    def __init__(self, inner=None):
        self.inner = inner
        self.frame = 0
        self.records = []

    def reset(self, position, heading):
        self.frame = 0
        self.records = []
        if self.inner is not None:
            self.inner.reset(position, heading)

    def update(self, position, heading, velocity_world, dt):
        self.frame += 1
        if self.inner is not None:
            self.inner.update(position, heading, velocity_world, dt)

    def directions(self, future, position, heading):
        out = future.directions if self.inner is None else self.inner.directions(future, position, heading)
        raw = None
        if hasattr(self.inner, "offsets_at"):   # the pace network's offsets before the gate, fading and turn limit
            raw = np.array(self.inner.offsets_at(future.times_s), dtype=np.float64)
        self.records.append(dict(raw_offsets=raw, frame=self.frame,
                                 position=np.array(position, dtype=np.float64)[:2].copy(),
                                 heading=float(heading), times=np.array(future.times_s),
                                 positions=np.array(future.positions), tangent=np.array(future.directions),
                                 facing=np.array(out)))
        return out


class Timers(dict):
    def add(self, name, seconds):
        self[name] = self.get(name, 0.0) + seconds


@contextlib.contextmanager
def patched(obj, name, wrapper_factory):
    original = getattr(obj, name)
    setattr(obj, name, wrapper_factory(original))
    try:
        yield original
    finally:
        setattr(obj, name, original)


def timed(timers, key, fn):
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            timers.add(key, time.perf_counter() - t0)
    return wrapper


@contextlib.contextmanager
def instrumented(addon, db):
    """Patch the bake for timing and recording; yields a dict filled during the bake:
    timers, job, facing recorder, query recorder."""
    from importlib import import_module
    bake = import_module(addon.__name__ + ".bridge.bake")
    op_module = import_module(addon.__name__ + ".operators.bake")
    footlock = import_module(addon.__name__ + ".core.footlock")
    action_writer = import_module(addon.__name__ + ".bridge.action_writer")
    output = import_module(addon.__name__ + ".core.output")
    metrics = import_module(addon.__name__ + ".core.metrics")
    state = dict(timers=Timers(), job=None, facing=None)
    timers = state["timers"]
    index = bake.search_index(db)
    queries = QueryRecorder(index)
    state["queries"] = queries

    def facing_factory(original):
        def make(context, db_):
            state["facing"] = FacingRecorder(original(context, db_))
            return state["facing"]
        return make

    def method_timer(key, keep_job=False):
        def factory(original):
            def wrapper(self, *args, **kwargs):
                if keep_job:
                    state["job"] = self
                return timed(timers, key, original)(self, *args, **kwargs)
            return wrapper
        return factory

    with contextlib.ExitStack() as stack:
        stack.enter_context(patched(op_module, "facing_model", facing_factory))
        stack.enter_context(patched(bake.BakeJob, "prepare", method_timer("prepare", keep_job=True)))
        stack.enter_context(patched(bake.BakeJob, "run_steps", method_timer("matching")))
        stack.enter_context(patched(bake.BakeJob, "finish", method_timer("finish")))
        stack.enter_context(patched(output, "assemble", lambda f: timed(timers, "pose_assembly", f)))
        stack.enter_context(patched(footlock, "lock_feet", lambda f: timed(timers, "foot_locking", f)))
        stack.enter_context(patched(metrics, "bake_metrics", lambda f: timed(timers, "metrics", f)))
        stack.enter_context(patched(action_writer, "write_action",
                                    lambda f: timed(timers, "keyframe_writing", f)))
        bake._indices[db.key] = queries
        try:
            yield state
        finally:
            bake._indices[db.key] = index


# ---------------------------------------------------------------------------------------
# Reading back and measuring

def read_back(ob, action, db):
    """World heads (T, B, 3) and toe tips (T, 2, 3) of the baked action, by frame_set."""
    import bpy
    scene = bpy.context.scene
    start, end = (int(round(f)) for f in action.frame_range)
    order = [ob.pose.bones.find(n) for n in db.bone_names]
    count = len(ob.pose.bones)
    head, tail = np.empty(count * 3, dtype=np.float32), np.empty(count * 3, dtype=np.float32)
    mw = np.array(ob.matrix_world)
    toes = [order[db.roles["left_toe"]], order[db.roles["right_toe"]]]
    heads, tips = [], []
    saved = scene.frame_current
    try:
        for f in range(start, end + 1):
            scene.frame_set(f)
            ob.pose.bones.foreach_get("head", head)
            ob.pose.bones.foreach_get("tail", tail)
            h, t = head.reshape(-1, 3).astype(np.float64), tail.reshape(-1, 3).astype(np.float64)
            heads.append(h[order])
            tips.append(t[toes])
    finally:
        scene.frame_set(saved)
    heads, tips = np.array(heads), np.array(tips)
    return heads @ mw[:3, :3].T + mw[:3, 3], tips @ mw[:3, :3].T + mw[:3, 3]


def body_heading(heads, roles):
    across = heads[:, roles["right_upleg"], :2] - heads[:, roles["left_upleg"], :2]
    return np.arctan2(across[:, 0], -across[:, 1])


def source_sliding(addon, db, target):
    """The toe-tip sliding measure on the source clips themselves (no mirrors): per clip,
    then the mean over clips (as tests/blender/test_bake.py), and over all frames pooled."""
    core = addon.core
    skeleton = addon.bridge.bake.target_skeleton(target, db)
    values, weights = [], []
    for c in np.flatnonzero(~db.clip_mirrored):
        rows = np.arange(db.clip_starts[c], db.clip_starts[c + 1])
        grot, gpos = core.output.clip_world_pose(db, c, skeleton)
        toes = skeleton.tails(grot, gpos)[:, [db.roles["left_toe"], db.roles["right_toe"]]]
        values.append(core.metrics.foot_sliding(toes, db.fps))
        weights.append(len(rows))
    source_rows = ~db.clip_mirrored[db.clip_index]
    planted = np.asarray(db.contacts, dtype=bool) & source_rows[:, None]
    return dict(clip_mean_mps=float(np.mean(values)), frame_weighted_mps=float(np.average(values, weights=weights)),
                clip_min_mps=float(np.min(values)), clip_max_mps=float(np.max(values)),
                planted_toe_height_median_m=float(np.median(db.toe_height[planted])),
                planted_toe_below_H_fraction=float(np.mean(db.toe_height[planted] < addon.core.metrics.SLIDE_HEIGHT_M)),
                planted_toe_speed_mean_mps=float(np.mean(db.toe_speed[planted])))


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


def quality(addon, name, path, heads, tips, db, sim, transitions_per_s):
    """The bake issue's quality figures from the read-back motion."""
    metrics = addon.core.metrics
    roles = db.roles
    hips = heads[:, roles["hips"]]
    count = len(hips)
    skip_s = SKIP_S.get(name, 1.0)
    skip = min(int(skip_s * FPS), count - 1)
    error = metrics.distance_to_polyline(hips[:, :2], path.points)
    progress = np.asarray(sim.path_s, dtype=np.float64)[:count]
    if len(progress) < count:  # resampled to another rate: nearest points instead
        progress = np.array([addon.core.path.nearest_forward(path, p, 0.0, path.length) for p in hips[:, :2]])
    moving = (np.arange(count) >= FPS) & (progress < path.length - 1.5)
    speed = metrics.smoothed_speed(hips[:, :2], FPS)
    drawn = path.speed_at(progress)
    heading = body_heading(heads, roles)
    facing = metrics.facing_error_deg(heading, path.tangent_at(progress))
    # Planted toes (the database's contact labels of the frames played): how high they stand
    # and how fast they move. The height-weighted sliding measure ignores toes above 2.5 cm,
    # so a bake whose planted toes float would look slide-free; these two show it.
    contacts = np.asarray(db.contacts[np.asarray(sim.rows)[:count]], dtype=bool)
    toe_speed = np.linalg.norm(np.gradient(tips[..., :2], axis=0) * FPS, axis=-1)
    planted_h = tips[..., 2][contacts]
    return dict(
        planted_toe_height_median_m=float(np.median(planted_h)) if planted_h.size else None,
        planted_toe_below_H_fraction=float(np.mean(planted_h < metrics.SLIDE_HEIGHT_M)) if planted_h.size else None,
        planted_toe_speed_mean_mps=float(np.mean(toe_speed[contacts])) if contacts.any() else None,
        frames=int(count), duration_s=(count - 1) / FPS, skip_s=skip_s,
        path_error_mean_m=float(error[skip:].mean()), path_error_max_m=float(error[skip:].max()),
        end_distance_m=float(np.linalg.norm(hips[-1, :2] - path.points[-1])),
        speed_mean_mps=float(speed[moving].mean()) if moving.any() else 0.0,
        drawn_speed_mean_mps=float(drawn[moving].mean()) if moving.any() else 0.0,
        speed_ratio=float(speed[moving].mean() / drawn[moving].mean()) if moving.any() else 0.0,
        foot_sliding_mps=metrics.foot_sliding(tips, FPS),
        max_joint_acceleration_mps2=metrics.max_joint_acceleration(heads, roles["hips"], FPS),
        facing_error_mean_deg=float(facing[moving].mean()) if moving.any() else 0.0,
        transitions_per_s=float(transitions_per_s),
    )


def failures(name, q, ms_per_frame, source_mps):
    """The bake issue's criteria this bake misses (list of short strings)."""
    out = []
    if q["path_error_mean_m"] > BAR["path_error_mean_m"]:
        out.append("mean path error")
    if q["path_error_max_m"] > MAX_ERROR_M.get(name, BAR["path_error_max_m"]):
        out.append("max path error")
    if q["end_distance_m"] > BAR["end_distance_m"]:
        out.append("end distance")
    if abs(q["speed_ratio"] - 1.0) > BAR["speed_ratio_tolerance"]:
        out.append("speed")
    if q["foot_sliding_mps"] > source_mps:
        out.append("toe sliding")
    if q["max_joint_acceleration_mps2"] > BAR["max_joint_acceleration_mps2"]:
        out.append("pops")
    if q["facing_error_mean_deg"] > MAX_FACING_DEG.get(name, BAR["facing_error_mean_deg"]):
        out.append("facing")
    if ms_per_frame is not None and ms_per_frame > BAR["ms_per_frame"]:
        out.append("speed per frame")
    return out


# ---------------------------------------------------------------------------------------
# Baking

def pace_status(addon, db):
    """(available, message): whether a PACE bake can get its network."""
    try:
        _, source = addon.bridge.pace.network_for(db)
        addon.bridge.pace.facing_model(db)
        return True, source
    except Exception as e:  # noqa: BLE001  (any failure: report it, bake TANGENT only)
        return False, f"{type(e).__name__}: {e}"


def bake_once(addon, db, target, instrument):
    """One operator bake of the scene's path; (action, seconds, state or None)."""
    import bpy
    if instrument:
        with instrumented(addon, db) as state:
            t0 = time.perf_counter()
            result = bpy.ops.motion_matching.bake()
            seconds = time.perf_counter() - t0
    else:
        state = None
        t0 = time.perf_counter()
        result = bpy.ops.motion_matching.bake()
        seconds = time.perf_counter() - t0
    if result != {'FINISHED'}:
        raise RuntimeError(f"bake returned {result}")
    return target.animation_data.action, seconds, state


def restore_action(target, action, slot):
    ad = target.animation_data_create()
    ad.action = action
    if action is not None and slot is not None:
        ad.action_slot = slot


def bake_path(addon, db, target, name, mode, trajectory_mode='BLEND', source_mps=None, keep_action=False,
              timing_repeats=5):
    """Bake suite path `name` with direction_mode `mode`: timings, quality, data for plots.

    All bakes start from the target's own action (restored before each), so they produce
    the same motion; the baked actions are removed unless keep_action (then the clean
    bake's action stays assigned)."""
    import bpy
    import harness
    settings = bpy.context.scene.motion_matching
    ad = target.animation_data_create()
    original, original_slot = ad.action, ad.action_slot
    settings.direction_mode = mode
    settings.trajectory_mode = trajectory_mode
    try:
        harness.suite_path(addon, name, target)
        path = addon.bridge.paths.path_from_object(settings.path, settings)
        action, instrumented_s, state = bake_once(addon, db, target, instrument=True)
        job = state["job"]
        heads, tips = read_back(target, action, db)
        frames = int(settings.result_frames)
        transitions_per_s = settings.result_transitions_per_second
        restore_action(target, original, original_slot)
        bpy.data.actions.remove(action)
        # The clean timing bakes: the same motion, nothing patched; the best of a few
        # (other processes share the CPUs).
        times = []
        for k in range(timing_repeats):
            action, seconds, _ = bake_once(addon, db, target, instrument=False)
            times.append(seconds)
            if k < timing_repeats - 1 or not keep_action:
                restore_action(target, original, original_slot)
                bpy.data.actions.remove(action)
        seconds = min(times)
    finally:
        settings.trajectory_mode = 'BLEND'
    sim = job.simulation
    q = quality(addon, name, path, heads, tips, db, sim, transitions_per_s)
    timers = dict(state["timers"])
    timers["other"] = instrumented_s - timers.get("prepare", 0) - timers.get("matching", 0) - timers.get("finish", 0)
    timers["finish_other"] = timers.get("finish", 0) - sum(timers.get(k, 0) for k in
                                                           ("pose_assembly", "foot_locking", "metrics",
                                                            "keyframe_writing"))
    ms = 1000.0 * seconds / frames
    contacts = db.contacts[sim.rows]
    record = dict(
        path=name, mode=mode, trajectory_mode=trajectory_mode, quality=q,
        operator_s=seconds, operator_s_all=times, ms_per_frame=ms, frames_per_s=frames / seconds, keyed_frames=frames,
        instrumented_s=instrumented_s, split_s=timers,
        split_ms_per_frame={k: 1000.0 * v / frames for k, v in timers.items()},
        searches=int(sim.search_count), transitions=len(sim.transitions), arrived=bool(sim.arrived),
        capped=bool(sim.capped), query_count=len(state["queries"].queries),
        failures=failures(name, q, ms, source_mps) if source_mps is not None else None,
    )
    data = dict(path_points=path.points, hips=heads[:, db.roles["hips"]], tips=tips, contacts=contacts,
                footprints=footprints(tips, contacts), futures=state["facing"].records if state["facing"] else [],
                heading=body_heading(heads, db.roles), path_s=np.asarray(sim.path_s),
                tangent=path.tangent_at(np.asarray(sim.path_s)), queries=state["queries"].queries,
                start=np.array(job.start[0]), start_heading=float(job.start[1]))
    return record, data


def run_suite(addon, db, target, modes=("TANGENT", "PACE"), paths=None, log=print):
    """Records (list) and plot data {(mode, path): data} of the whole suite."""
    paths = list(paths or path_suite.SUITE)
    source = source_sliding(addon, db, target)
    pace_ok, pace_message = pace_status(addon, db)
    modes = [m for m in modes if m != "PACE" or pace_ok]
    # Warm-up: the first bake builds the search index (and loads the pace network).
    import bpy
    import harness
    warm = {}
    ad = target.animation_data_create()
    original, original_slot = ad.action, ad.action_slot
    for mode in modes:
        bpy.context.scene.motion_matching.direction_mode = mode
        harness.suite_path(addon, paths[0], target)
        action, seconds, _ = bake_once(addon, db, target, instrument=False)
        warm[mode] = dict(seconds=seconds, frames=int(bpy.context.scene.motion_matching.result_frames))
        restore_action(target, original, original_slot)
        bpy.data.actions.remove(action)
    records, data = [], {}
    for mode in modes:
        for name in paths:
            record, d = bake_path(addon, db, target, name, mode, source_mps=source["clip_mean_mps"])
            records.append(record)
            data[(mode, name)] = d
            q = record["quality"]
            log(f"  {mode:7s} {name:15s} {record['keyed_frames']:4d} frames {record['ms_per_frame']:5.2f} ms/frame "
                f"path {q['path_error_mean_m']:.3f}/{q['path_error_max_m']:.3f} m  end {q['end_distance_m']:.2f} m  "
                f"speed x{q['speed_ratio']:.2f}  slide {q['foot_sliding_mps']:.3f}  acc "
                f"{q['max_joint_acceleration_mps2']:.0f}  facing {q['facing_error_mean_deg']:.1f} deg  "
                f"{', '.join(record['failures']) or 'ok'}")
    return dict(records=records, source_sliding=source, pace_available=pace_ok, pace_message=pace_message,
                modes=modes, warm_up=warm), data


def rejoin_comparison(addon, db, target, log=print):
    """The off-path start baked with the future trajectory DIRECT and BLEND (TANGENT
    facing): records and plot data per trajectory mode (the paper's Fig. 3 on a bake)."""
    out, data = {}, {}
    for tm in ("DIRECT", "BLEND"):
        record, d = bake_path(addon, db, target, "off_path_start", "TANGENT", trajectory_mode=tm)
        hips, pts = d["hips"], d["path_points"]
        error = addon.core.metrics.distance_to_polyline(hips[:, :2], pts)
        within = np.flatnonzero(error <= 0.15)
        record["rejoin_s"] = float(within[0] / FPS) if len(within) else None
        # In the character's start frame the path runs along y = +2 m: how far past it the
        # hips swing while rejoining.
        local = to_start_frame(hips[:, :2], d["start"], d["start_heading"])
        path_y = float(np.median(to_start_frame(pts, d["start"], d["start_heading"])[:, 1]))
        record["overshoot_m"] = float(max(0.0, np.max(local[:, 1] - path_y)))
        out[tm], data[tm] = record, d
        q = record["quality"]
        log(f"  off_path_start {tm:6s}: rejoined (within 0.15 m) after {record['rejoin_s']} s, path error "
            f"after 3 s {q['path_error_mean_m']:.3f}/{q['path_error_max_m']:.3f} m, facing "
            f"{q['facing_error_mean_deg']:.1f} deg")
    return out, data


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="write the records to this file")
    parser.add_argument("--paths", nargs="+", default=None)
    parser.add_argument("--modes", nargs="+", default=["TANGENT", "PACE"])
    args = parser.parse_args(argv)
    import bpy
    import harness
    addon = harness.load_addon()
    harness.import_database_scene()
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = FPS, 1.0
    target = harness.make_character()
    db = addon.bridge.store.get(scene.motion_matching.database_key)
    suite, _ = run_suite(addon, db, target, args.modes, args.paths)
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(suite, indent=2))


if __name__ == "__main__":
    main()
