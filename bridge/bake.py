# SPDX-License-Identifier: GPL-3.0-or-later
"""Bake: one BakeRequest in (bridge.request), one BakeResult out.

    job = BakeJob(request)      # reads the Blender data: database, rig, path, start pose
    for fraction in job.steps(): ...   # motion matching (core.matching), with progress
    result = job.finish()       # pose, feet, figures, keys (bridge.action_writer)

`bake(request)` does all three. The rig is reached through its strategy (bridge.target:
keyed directly or retargeted), the statistics and checks are core's (core.gait, core.path,
core.metrics). The path the matcher follows, the overlay draws and the
figures are measured against is built once, by `path_as_baked`.
"""

import time
from dataclasses import replace

import numpy as np

import mathutils

from ..core import matching, metrics, sampling
from ..core import ground_steps
from ..core import marks as core_marks
from ..core.errors import MotionMatchingError
from ..core.gait import database_speed_range, gait_speeds, gait_tags
from ..core.pace_facing import PaceFacing
from ..core.pace_speed import paced_path
from ..core.path import DEFAULT_SPEED_LIMITS_M_S, check_frame_range, check_start_on_path, with_arrival
from ..core.retarget import path_in_capture_space
from ..core.search import SearchIndex
from . import action_writer, ground, pace, paths, store
from .request import BakeResult
from .target import animated_before, target_for

_indices = {}
_results = {}      # action name -> BakeResult of the bakes this session (the overlay reads them)


class BakeError(MotionMatchingError):
    pass


def search_index(db):
    """The search index of a database (built once per database key)."""
    index = _indices.get(db.key)
    if index is None:
        _indices.clear()
        index = _indices[db.key] = SearchIndex(db.normalised_features, db.candidate)
    return index


def database(request):
    """The built database the request names; BakeError when there is none."""
    db = store.get(request.database_key, request.cache_dir)
    if db is None:
        raise BakeError("The motion database is empty: import mocap and click Build Database first")
    return db


def path_as_baked(path_object, request, db=None, network=None):
    """The core Path the bake follows: the object's points with the request's speed
    settings, drawn speeds clamped to what `db` covers, an untimed stroke paced by
    `network` when the request says so, and the arrival taper; with marks
    (request.marks), re-timed to meet them instead (core.marks: timing, holds, gait
    speeds; MarkError for marks it cannot meet). Without `db` (no database built yet)
    speeds are not clamped."""
    limits = None if db is None else database_speed_range(db)
    path = paths.path_from_object(path_object, request, speed_limits=limits)
    if network is not None and request.pace_untimed:
        path = paced_path(path, network)          # untimed strokes slow before corners
    if not request.marks:
        return with_arrival(path)
    character = request.target.name if request.target is not None else None
    core_marks.check(request.marks, path.length, request.frame_start, request.scene_fps, character,
                     None if db is None else gait_tags(db))
    gaits = [m.gait for m in request.marks]
    return core_marks.scheduled_path(path, request.marks, request.frame_start, request.scene_fps,
                                     limits or DEFAULT_SPEED_LIMITS_M_S,
                                     None if db is None else gait_speeds(db, gaits),
                                     None if db is None else core_marks.gait_speed_ranges(db, gaits))


SIMULATION_SHARE = 0.85         # of BakeJob.run's progress: the simulation; the rest the stages after it
NON_UNIFORM_SCALE = 1e-4        # relative spread of the object's scale axes that counts as non-uniform


def check_target_keeps_result(ob, world):
    """BakeError for a target whose baked action would not survive or would be wrong:
    linked without an editable library override (the action would have no user after
    save), or at world matrix `world` (4, 4) of scale 0, mirrored (negative) or
    non-uniform scale."""
    editable = getattr(ob, "is_editable", ob.library is None)
    if ob.library is not None or not editable:
        source = ob.library.filepath if ob.library is not None else "a library"
        raise BakeError(f"Target '{ob.name}' is linked from {source}: an action baked onto it would be lost "
                        f"on save. Make a library override (Object > Library Override > Make) and bake onto that")
    m = np.asarray(world)[:3, :3]
    shown = ", ".join(f"{v:.3g}" for v in mathutils.Matrix(np.asarray(world).tolist()).to_scale())
    if not np.all(np.isfinite(np.asarray(world))):
        raise BakeError(f"Target '{ob.name}' has a transform with NaN or infinite values (scale {shown}): "
                        f"reset its location, rotation and scale")
    scale = np.linalg.svd(m, compute_uv=False)
    if scale.min() < 1e-6:
        raise BakeError(f"Target '{ob.name}' has scale 0 ({shown}): set its scale (and its parents') to 1")
    if np.linalg.det(m) < 0.0:
        raise BakeError(f"Target '{ob.name}' is mirrored (scale {shown}, negative): the baked feet would float. "
                        f"Give it a positive scale (mirror the path instead)")
    if scale.max() / scale.min() - 1.0 > NON_UNIFORM_SCALE:
        raise BakeError(f"Target '{ob.name}' has a non-uniform scale ({shown}): the baked legs would stretch. "
                        f"Give it the same scale on all three axes")


class BakeJob:
    """One bake of `request` (bridge.request.BakeRequest), in three steps. The rig is
    baked onto through its strategy (bridge.target): a rig with the capture's skeleton
    keyed directly, any other humanoid retargeted; both are matched at the capture's size
    (the path scaled by 1/target.scale about where the rig stands)."""

    def __init__(self, request):
        started = time.perf_counter()
        self.request = request
        self.timings_s = {}
        self.warnings = []
        if request.target is None:
            raise BakeError("No target: choose the armature to animate in Bake > Target")
        if request.path_object is None:
            raise BakeError("No path: draw one with Add Path, or choose a Grease Pencil or curve object in Path")
        check_frame_range(request.frame_start, 0.0, request.scene_fps)    # before the start pose is read there
        self.db = database(request)
        check_target_keeps_result(request.target, request.target_world)
        self.target = target_for(request.target, self.db, request.scene, request.scene_fps, request.target_world,
                                 dict(request.target_bone_map), request.reference_frame)
        self.network, self.network_source = None, None
        if request.facing == 'PACE':
            self.network, self.network_source, warning = pace.network_for(self.db, request.cache_dir)
            if warning:
                self.warnings.append(warning)
        self.path = path_as_baked(request.path_object, request, self.db, self.network)
        self.start = self.target.start(request.frame_start)      # (position, heading, pose at the capture's size)
        self.match_path = path_in_capture_space(self.path, self.start[0], self.target.scale)
        check_start_on_path(self.path, self.start[0], request.max_start_distance_m, request.match.progress_window_m)
        self.max_duration_s = request.match.max_duration_s if request.match.max_duration_s > 0 else \
            matching.automatic_max_duration_s(self.match_path, self.db, request.match)
        check_frame_range(request.frame_start, self.max_duration_s, request.scene_fps)
        self.ground = ground.for_bake(request, self.path, self.start[0], self.warnings, self.timings_s)
        if self.ground is not None and not request.use_foot_locking:
            self.warnings.append("The character walks on the ground only with Foot Locking on: baked on the flat "
                                 "floor (turn Foot Locking on)")
        self.step = None        # a step too high to walk that the bake stops before (core.ground_steps.Step)
        self.path_end_xy = self.path.points[-1]
        if self.ground is not None and request.use_foot_locking:
            self.stop_before_step(ground.step_in_the_way(self.ground, self.path))
        self.simulation = None
        self.result = None
        self.timings_s["prepare"] = time.perf_counter() - started - self.timings_s.get("ground", 0.0)

    def stop_before_step(self, step):
        """Bake only the path before `step` (a core.ground_steps.Step too high to walk; None:
        the whole path), with the marks before it, and warn naming where the step is;
        GroundError when too little path is left before it."""
        if step is None:
            return
        request = self.request
        stop_m = ground_steps.stop_distance_m(step)
        path = ground_steps.stopped_before(self.path, stop_m)
        where = f"The path crosses {step.describe()}: too high to walk (over " \
                f"{ground_steps.MAX_STEP_HEIGHT_M:.2f} m)"
        if path is None:
            raise ground.GroundError(f"{where}, and it leaves less than {ground_steps.MIN_LENGTH_M} m of path before it: "
                                     f"nothing to bake. "
                                     f"Draw the path around it, or give the ground a ramp or stairs there")
        self.step = step
        self.path = path
        self.request = replace(request, marks=ground_steps.marks_before(request.marks, path.length))
        self.match_path = path_in_capture_space(path, self.start[0], self.target.scale)
        if request.match.max_duration_s <= 0:
            self.max_duration_s = matching.automatic_max_duration_s(self.match_path, self.db, request.match)
        self.warnings.append(f"{where}; baked as far as it goes, to {path.length:.1f} m along the path "
                             f"({ground_steps.STOP_BEFORE_STEP_M:.1f} m before it)")

    def steps(self):
        """Run the simulation; yields the fraction of the path done (for progress bars).
        Where the clips could not keep a mark's facing target (facing_warnings) it runs
        again with the path facing on those stretches, and says so."""
        started = time.perf_counter()
        yield from self.simulate(self.request.marks)
        failed = self.facing_warnings()
        self.facing_fell_back = ", ".join(f"mark {mark.number}" for mark, _ in failed)
        if failed:
            numbers = {mark.number for mark, _ in failed}
            marks = tuple(replace(m, facing_mode='PATH') if m.number in numbers else m for m in self.request.marks)
            yield from self.simulate(marks)
            self.warnings += [f"{text}; baked facing along the path there instead" for _, text in failed]
        self.timings_s["simulate"] = time.perf_counter() - started

    def simulate(self, marks):
        """One simulation directed by `marks` into self.simulation (yields the fraction done)."""
        facing = PaceFacing(self.network.copy()) if self.network is not None else None
        position, heading, pose = self.start
        settings = replace(self.request.match, max_duration_s=self.max_duration_s)
        if marks:                        # timing, holds, gaits by their clips' tags, facings (core.marks)
            settings, facing = core_marks.directed(settings, facing, marks, self.path, self.match_path,
                                                   self.start[0])
        steps = matching.simulation_steps(self.db, search_index(self.db), self.match_path, position, heading, pose,
                                          settings, facing, record=self.request.record)
        while True:
            try:
                fraction = next(steps)
            except StopIteration as done:
                self.simulation = done.value
                break
            yield fraction

    def facing_warnings(self):
        """[(mark, message)] for the target marks whose facing the clips could not keep (no
        such sideways or backward motion): the mean error over the mark's stretch, in degrees."""
        sim, k = self.simulation, self.path.length / self.match_path.length
        position = self.start[0] + (sim.root_position - self.start[0]) * k      # world metres
        errors = core_marks.target_facing_errors_deg(np.asarray(sim.path_s) * k, position, sim.root_heading,
                                                     core_marks.target_segments(self.request.marks, self.path.length),
                                                     fps=sim.fps)
        return [(mark, f"Mark {mark.number} faces '{mark.facing_target}' while travelling, but the clips kept it only "
                       f"within {error:.0f} deg on average (more than {core_marks.TARGET_FACING_LIMIT_DEG:.0f}): the "
                       f"database lacks such sideways or backward motion there")
                for mark, error in errors if error > core_marks.TARGET_FACING_LIMIT_DEG]

    def run(self):
        """The whole bake as a generator of the fraction done (0 to 1): the simulation
        (`steps`), then the stages after it (`stages`: pose, feet, figures, keys). Closed
        before its end (Esc), it leaves the scene as it was; once done, self.result is the
        BakeResult."""
        if self.simulation is None:
            for fraction in self.steps():
                yield SIMULATION_SHARE * fraction
        for fraction in self.stages():
            yield SIMULATION_SHARE + (1.0 - SIMULATION_SHARE) * fraction

    def finish(self):
        """Run what is left of the bake (`run`); the BakeResult."""
        if self.result is None:
            for _ in self.run():
                pass
        return self.result

    def continued(self):
        """The pose and velocities the target has at Frame Start when it is animated before
        it (target.continued), else None."""
        request = self.request
        if not animated_before(request.target, request.frame_start):
            return None
        return self.target.continued(request.frame_start, self.start[0], self.warnings)

    def stages(self):
        """Pose the simulation, pin the feet, measure, write the keys, as a generator of the
        fraction of these stages done; sets self.result. Only the key writing touches
        Blender data, and closing it half-way removes what it wrote."""
        request, sim, timings, origin = self.request, self.simulation, self.timings_s, self.start[0]
        clock = time.perf_counter()
        continued = self.continued()      # animation before Frame Start: the bake starts from it
        baked = None
        stages = self.target.pose_stages(sim, origin, continued, request.match.halflife_s, request.use_foot_locking,
                                         ground=self.ground)
        for done, (stage, baked) in enumerate(stages, start=1):
            timings[stage] = _lap(clock)
            yield 0.2 * done
            clock = time.perf_counter()
        baked = self.target.at_target_size(baked, origin)
        clock = time.perf_counter()
        keyed = self.keyed_motion(baked)
        figures = self.figures(keyed)
        timings["figures"] = _lap(clock)
        yield 0.5
        action = None
        if request.write_action:
            clock = time.perf_counter()
            name = f"{request.target.name}_{request.path_object.name}_MotionMatching"
            writing = action_writer.write_action_steps(request.target, name, self.target.keyed_names(),
                                                       keyed.rotations, keyed.root_location, request.frame_start,
                                                       switches=self.target.switches())
            try:
                while True:
                    yield 0.5 + 0.5 * next(writing)
            except StopIteration as done:
                action = done.value
            finally:
                writing.close()      # closed early (Esc): the writer removes its action
            figures["keyed_frames"] = len(keyed.rotations)
            timings["write"] = _lap(clock)
        timings["total"] = sum(timings.values())
        result = BakeResult(action=action, figures=figures, path=self.path, simulation=sim, baked=baked, keyed=keyed,
                            hips_trajectory=baked.world_positions[:, self.target.hips_index()],
                            timings_s=dict(timings), warnings=tuple(self.warnings),
                            network_source=self.network_source)
        result = result.with_unfinished_warning(self.max_duration_s, request.match.max_duration_s > 0)
        if action is not None:
            _results.clear()                 # only the latest bake is drawn
            _results[action.name] = result
        self.result = result
        yield 1.0

    def keyed_motion(self, baked):
        """The BakedMotion the action holds, as Blender will show it: the channels of `baked`
        (at the database rate) resampled to the scene's frame rate (what the writer keys),
        posed on the target in world space (target.keyed_motion). Rows are the nearest
        database frame's."""
        fps = self.request.scene_fps
        rotations, location = sampling.resample_channels(baked.rotations, baked.root_location, baked.fps, fps)
        rows = np.asarray(baked.rows)[np.minimum(np.rint(np.arange(len(rotations)) * baked.fps / fps).astype(int),
                                                 len(baked.rows) - 1)]
        return self.target.keyed_motion(rotations, location, rows, fps)

    def figures(self, keyed, skip_s=1.0):
        """core.metrics.keyed_figures of the bake as keyed (keyed_motion: world metres, the
        scene's frame rate, the drawn path; path errors after skip_s), measured on the
        target's own bones (its hips, its toe tips)."""
        figures = metrics.keyed_figures(self.path, self.simulation, keyed, self.target.hips_index(),
                                        self.target.toe_tips(keyed), self.target.scale, skip_s,
                                        facing_fell_back=getattr(self, "facing_fell_back", ""))
        if getattr(self, "step", None) is not None:      # stopped before a step: the drawn end not reached
            hips_xy = keyed.world_positions[-1, self.target.hips_index(), :2]
            figures.update(arrived=False, end_reason='step_too_high',
                           end_distance_m=float(np.linalg.norm(hips_xy - self.path_end_xy)))
        return figures


def _lap(clock):
    return time.perf_counter() - clock


def bake(request):
    """Run `request` to the end; returns its BakeResult (MotionMatchingError for the user)."""
    return BakeJob(request).finish()


def result_for(action_name):
    """The BakeResult that keyed the action of this name this session, or None."""
    return _results.get(action_name)


def forget_results():
    _results.clear()
