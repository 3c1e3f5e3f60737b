# SPDX-License-Identifier: GPL-3.0-or-later
"""Bake: one BakeRequest in (bridge.request), one BakeResult out.

    job = BakeJob(request)      # reads the Blender data: database, rig, path, start pose
    for fraction in job.steps(): ...   # motion matching (core.matching), with progress
    result = job.finish()       # pose, feet, figures, keys (bridge.action_writer)

`bake(request)` does all three. The path the matcher follows, the overlay draws and the
figures are measured against is built once, by `path_as_baked`.
"""

import time
from dataclasses import replace

import numpy as np

from ..core import features as feat
from ..core import fk, footlock, gait, inertialize, matching, metrics, output, quat, sampling
from ..core import marks as core_marks
from ..core import retarget as core_retarget
from ..core.errors import MotionMatchingError
from ..core.pace_facing import PaceFacing
from ..core.pace_speed import paced_path
from ..core.path import DEFAULT_SPEED_LIMITS_M_S, MIN_LENGTH_M, nearest_forward, with_arrival
from ..core.search import SearchIndex
from ..core.skeleton import Skeleton
from . import action_writer, armature, pace, paths, retarget, store
from .request import BakeResult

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


def database_speed_range(db):
    """(slowest, fastest) travel speed in m/s the database covers (candidate frames' root
    speed, 5th and 99th percentiles): drawn speeds are clamped to it."""
    speed = np.linalg.norm(db.root_velocity[db.candidate], axis=1)
    return max(0.3, float(np.percentile(speed, 5))), max(0.6, float(np.percentile(speed, 99)))


def database(request):
    """The built database the request names; BakeError when there is none."""
    db = store.get(request.database_key, request.cache_dir)
    if db is None:
        raise BakeError("The motion database is empty: import mocap and click Build Database first")
    return db


def target_skeleton(ob, db):
    """The target's skeleton in the database's bone order; BakeError if bones differ."""
    if ob.type != 'ARMATURE':
        raise BakeError(f"Target '{ob.name}' is a {ob.type.lower()} object, not an armature")
    full = armature.skeleton_of(ob)
    lookup = {n: i for i, n in enumerate(full.names)}
    missing = [n for n in db.bone_names if n not in lookup]
    if missing:
        shown = ", ".join(missing[:8]) + (f" and {len(missing) - 8} more" if len(missing) > 8 else "")
        raise BakeError(f"Target '{ob.name}' lacks bones the database needs: {shown}. "
                        f"Bake onto a rig with the motion capture's skeleton (for example an imported clip)")
    index = [lookup[n] for n in db.bone_names]
    parents = np.array([db.bone_names.index(full.names[full.parents[i]]) if full.parents[i] >= 0 and
                        full.names[full.parents[i]] in db.bone_names else -1 for i in index])
    if not np.array_equal(parents, db.parents):
        bad = int(np.flatnonzero(parents != db.parents)[0])
        raise BakeError(f"Target '{ob.name}': bone '{db.bone_names[bad]}' has another parent than in the database")
    return Skeleton(list(db.bone_names), parents, full.rest[index], full.lengths[index])


def start_state(ob, scene, frame, roles, in_draw=False):
    """Root ground position (2,), heading (radians) and pose features (15,) of armature
    `ob` posed at `frame` (bridge.armature.world_heads_at; in_draw: while the viewport
    draws). roles: role -> bone name on `ob` (hips, upper legs, feet)."""
    world, names = armature.world_heads_at(ob, scene, frame, in_draw)
    j = {role: world[names.index(bone)][None] for role, bone in roles.items()}
    root_xy, heading = feat.root_frame(j["hips"], j["left_upleg"], j["right_upleg"])
    origin = np.array([root_xy[0, 0], root_xy[0, 1], 0.0])
    pose = np.zeros(15)
    if "left_foot" in j and "right_foot" in j:
        pose[feat.LEFT_FOOT_POSITION] = feat.to_local3(j["left_foot"][0] - origin, heading[0])
        pose[feat.RIGHT_FOOT_POSITION] = feat.to_local3(j["right_foot"][0] - origin, heading[0])
        if not in_draw and animated_before(ob, frame):
            # Animation before the start: the bake continues its velocities (the first search
            # matches a moving pose, not a standing start).
            before, _ = armature.world_heads_at(ob, scene, frame - 1)
            fps = scene.render.fps / scene.render.fps_base
            for role, part in (("left_foot", feat.LEFT_FOOT_VELOCITY), ("right_foot", feat.RIGHT_FOOT_VELOCITY),
                               ("hips", feat.HIP_VELOCITY)):
                pose[part] = feat.to_local3((j[role][0] - before[names.index(roles[role])]) * fps, heading[0])
    return root_xy[0], float(heading[0]), pose


def continue_from(ob, scene, frame, db, matrix_world):
    """(root-relative rotations (B, 4), angular velocities (B, 3) rad/s, root bone relative
    position (3,) and velocity (3,) m/s) of armature `ob` at `frame` from its animation
    (frames frame - 1 and frame), in the database's bone order and root frame, posed by
    matrix_world (4, 4): the one the bake poses with, at the capture's size
    (core.inertialize.inertialized_pose's start)."""
    clip = armature.read_clip(ob, scene, frame_range=(frame - 1, frame))
    grot, gpos = fk.to_world(np.asarray(matrix_world), *fk.forward(clip.skeleton, clip.rotations,
                                                                    clip.root_location))
    index = [clip.skeleton.names.index(n) for n in db.bone_names]
    grot, gpos = grot[:, index], gpos[:, index]
    roles = db.roles
    root_xy, heading = feat.root_frame(gpos[:, roles["hips"]], gpos[:, roles["left_upleg"]],
                                       gpos[:, roles["right_upleg"]])
    unyaw = quat.inv(quat.from_angle_z(heading))
    g = quat.mul(unyaw[:, None], grot)
    origin = np.concatenate([root_xy, np.zeros((2, 1))], axis=1)
    p = quat.mul_vec(unyaw, gpos[:, 0] - origin)
    return inertialize.state_between(g, p, scene.render.fps / scene.render.fps_base)


def animated_before(ob, frame):
    """True when armature `ob`'s action has keys before `frame` (a bake there continues it)."""
    action = ob.animation_data.action if ob.animation_data else None
    return action is not None and action.frame_range[0] < frame - 1e-3


def database_roles(db):
    """role -> bone name of the database's skeleton (the target shares it)."""
    return {role: db.bone_names[i] for role, i in db.roles.items()}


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


def gait_tags(db):
    """The gait tags the database's clips have (core.gait.clip_tags, or the user's)."""
    return {tag for text in db.clip_tags for tag in gait.parse_tags(text)}


def gait_speeds(db, gaits=()):
    """mark gait -> the database's typical travel speed (m/s) there: for 'WALK' and 'RUN'
    the median root speed of the candidate frames of that gait label at a speed that asks
    for it (core.gait.desired_gait: a run's start and stop frames are not its pace); for
    any other gait in `gaits` the median of the moving candidate frames of the clips with
    its tag."""
    speed = np.linalg.norm(db.root_velocity, axis=1)
    typical = {}
    for mark, label in (('WALK', gait.WALK), ('RUN', gait.RUN)):
        frames = db.candidate & (db.gait == label) & (gait.desired_gait(speed) == label)
        if np.any(frames):
            typical[mark] = float(np.median(speed[frames]))
    for mark in set(gaits) - {'AUTO', 'WALK', 'RUN'}:
        frames = db.candidate & gait.rows_with_tag(db.clip_tags, db.clip_index, core_marks.gait_tag(mark)) & \
            (speed >= gait.STAND_BELOW_M_S)
        if np.any(frames):
            typical[mark] = float(np.median(speed[frames]))
    return typical


SIMULATION_SHARE = 0.85         # of BakeJob.run's progress: the simulation; the rest the stages after it
# Blender's frame limits (MAXFRAME, MINAFRAME): keys beyond them collapse.
MAX_FRAME = 1048574
MIN_FRAME = -1048574
NON_UNIFORM_SCALE = 1e-4        # relative spread of the object's scale axes that counts as non-uniform


def check_target_keeps_result(ob):
    """BakeError for a target whose baked action would not survive or would be wrong:
    linked without an editable library override (the action would have no user after
    save), scale 0, mirrored (negative) or non-uniform scale; else its world matrix
    (world_matrix)."""
    editable = getattr(ob, "is_editable", ob.library is None)
    if ob.library is not None or not editable:
        source = ob.library.filepath if ob.library is not None else "a library"
        raise BakeError(f"Target '{ob.name}' is linked from {source}: an action baked onto it would be lost "
                        f"on save. Make a library override (Object > Library Override > Make) and bake onto that")
    world = world_matrix(ob)
    m = np.array(world)[:3, :3]
    shown = ", ".join(f"{v:.3g}" for v in world.to_scale())
    if not np.all(np.isfinite(np.array(world))):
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
    return world


def world_matrix(ob):
    """The object's world matrix as evaluated now (ob.matrix_world is stale after a script
    sets its location, rotation or scale until the depsgraph is evaluated)."""
    import bpy
    return ob.evaluated_get(bpy.context.evaluated_depsgraph_get()).matrix_world.copy()


def object_scale(world):
    """The uniform scale of an object of world matrix `world` (check_target_keeps_result
    refuses any other); exactly 1.0 within 1e-6."""
    scale = float(np.cbrt(np.linalg.det(np.array(world)[:3, :3])))
    return 1.0 if abs(scale - 1.0) < 1e-6 else scale


def about_start(position_xy, scale):
    """(4, 4) world matrix of the scaling by `scale` about the ground point position_xy (2,)."""
    m = np.diag([scale, scale, scale, 1.0])
    m[:2, 3] = np.asarray(position_xy, dtype=np.float64)[:2] * (1.0 - scale)
    return m


def check_start_on_path(path, position, request):
    """BakeError when the character at `position` (2,) cannot start along `path` (world):
    farther than request.max_start_distance_m from where its progress starts (the path's
    nearest point within its first metres, as core.matching starts), or with less than
    core.path.MIN_LENGTH_M of the path ahead of that point."""
    window = max(request.match.progress_window_m, 3.0)
    s0 = nearest_forward(path, position, 0.0, window)
    start_m = float(np.linalg.norm(path.position_at(s0) - position))
    if start_m > request.max_start_distance_m:
        s_any = nearest_forward(path, position, 0.0, path.length)
        near_m = float(np.linalg.norm(path.position_at(s_any) - position))
        where = "" if near_m > request.max_start_distance_m - 1e-6 else (
            f" (it stands {near_m:.2f} m from a later part, {path.length - s_any:.2f} m before the path's end; "
            f"the walk begins at the path's start)")
        raise BakeError(f"The character is {start_m:.2f} m from the path's start{where}, farther than "
                        f"{request.max_start_distance_m:g} m: move the character or the path")
    remaining_m = path.length - s0
    s_any = nearest_forward(path, position, 0.0, path.length)
    if np.linalg.norm(path.position_at(s_any) - position) + MIN_LENGTH_M < start_m:
        # Nearer to a later part than to the start (a path ending just behind the
        # character): what lies ahead of the character is what is left after that part.
        remaining_m = min(remaining_m, path.length - s_any)
    if remaining_m < MIN_LENGTH_M:
        raise BakeError(f"Only {remaining_m:.2f} m of the path lies ahead of the character's nearest point on it "
                        f"(at least {MIN_LENGTH_M:g} m): the path ends at or behind the character. Draw it from "
                        f"the character forward, or move the character to the path's start")


def check_frame_range(frame_start, max_duration_s, scene_fps):
    """BakeError when the keys of a bake starting at frame_start and lasting up to
    max_duration_s at scene_fps would leave Blender's frame range."""
    last = frame_start + int(np.ceil(max_duration_s * scene_fps))
    if not MIN_FRAME <= frame_start <= MAX_FRAME:
        raise BakeError(f"Frame Start {frame_start} is outside Blender's frame range ({MIN_FRAME} to {MAX_FRAME}): "
                        f"set a Frame Start inside it")
    if last > MAX_FRAME:
        raise BakeError(f"Frame Start {frame_start}: a bake of up to {max_duration_s:.0f} s (Max Length) at "
                        f"{scene_fps:g} fps would key frames up to {last}, past Blender's last frame {MAX_FRAME}: "
                        f"lower Frame Start or Max Length")


class BakeJob:
    """One bake of `request` (bridge.request.BakeRequest), in three steps."""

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
        world = check_target_keeps_result(request.target)     # one depsgraph evaluation (tens of ms)
        self.world = np.array(world)
        # A rig with the capture's own skeleton is keyed directly; any other humanoid through
        # its bone map (bridge.retarget): matched on the capture skeleton, then transferred.
        self.retarget = None
        bone_map = dict(request.target_bone_map)
        if request.target.type == 'ARMATURE' and not retarget.uses_capture_skeleton(request.target, self.db, bone_map):
            self.retarget = retarget.retargeter(request.target, self.db, request.scene, bone_map,
                                                request.reference_frame)
            self.skeleton = retarget.source_skeleton(self.db)
        else:
            self.skeleton = target_skeleton(request.target, self.db)
        self.network, self.network_source = None, None
        if request.facing == 'PACE':
            self.network, self.network_source, warning = pace.network_for(self.db, request.cache_dir)
            if warning:
                self.warnings.append(warning)
        self.path = path_as_baked(request.path_object, request, self.db, self.network)
        self.object_scale = 1.0
        if self.retarget is None:
            # A rig at a uniform scale k is matched at the capture's size, as a retarget by
            # k: the path scaled by 1/k about where it stands, the pose scaled back (stages).
            self.object_scale = object_scale(world)
            position, heading, pose = start_state(request.target, request.scene, request.frame_start,
                                                  database_roles(self.db))
            self.start = (position, heading, pose / self.object_scale)
            self.match_path = core_retarget.path_in_capture_space(self.path, position, self.object_scale)
        else:
            # Matched in capture space: the path scaled by 1/k about where the target stands.
            scale = self.retarget.scale
            position, heading, pose = start_state(request.target, request.scene, request.frame_start,
                                                  retarget.start_roles(self.retarget))
            self.start = (position, heading, pose / scale)
            self.match_path = core_retarget.path_in_capture_space(self.path, position, scale)
        check_start_on_path(self.path, self.start[0], request)
        self.max_duration_s = request.match.max_duration_s if request.match.max_duration_s > 0 else \
            matching.automatic_max_duration_s(self.match_path, self.db, request.match)
        check_frame_range(request.frame_start, self.max_duration_s, request.scene_fps)
        self.simulation = None
        self.result = None
        self.timings_s["prepare"] = time.perf_counter() - started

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

    def capture_size_world(self):
        """(4, 4) the target's object matrix without its scale about the start: the capture
        skeleton's pose at the capture's size (a rig with the capture's own skeleton)."""
        world = np.array(self.request.target.matrix_world)
        return np.linalg.inv(about_start(self.start[0], self.object_scale)) @ world

    def continued(self):
        """The pose and velocities the target has at Frame Start when it is animated before
        it, else None: on a rig with the capture's skeleton in the database's root frame at
        the capture's size (continue_from), on a retargeted one in its keyed channels
        (bridge.retarget.continue_from)."""
        request = self.request
        if not animated_before(request.target, request.frame_start):
            return None
        if self.retarget is not None:
            unkeyed = retarget.unkeyed_before(self.retarget, request.target, request.scene, request.frame_start)
            if unkeyed:
                shown = ", ".join(unkeyed[:4]) + (f" and {len(unkeyed) - 4} more" if len(unkeyed) > 4 else "")
                self.warnings.append(f"'{request.target.name}' is animated before Frame Start, but not on what the "
                                     f"bake keys ({shown}): the bake starts from a standing start, not from its pose")
                return None
            return retarget.continue_from(self.retarget, request.target, request.scene, request.frame_start)
        return continue_from(request.target, request.scene, request.frame_start, self.db, self.capture_size_world())

    def stages(self):
        """Pose the simulation, pin the feet, measure, write the keys, as a generator of the
        fraction of these stages done; sets self.result. Only the key writing touches
        Blender data, and closing it half-way removes what it wrote."""
        request, db, sim, timings = self.request, self.db, self.simulation, self.timings_s
        clock = time.perf_counter()
        continued = self.continued()      # animation before Frame Start: the bake starts from it
        if self.retarget is not None:
            baked = output.assemble(db, sim, self.skeleton, np.eye(4), request.match.halflife_s)
            timings["pose"] = _lap(clock)
            yield 0.1
            clock = time.perf_counter()
            baked = retarget.transfer(self.retarget, db, baked, self.start[0], request.use_foot_locking, continued,
                                      request.match.halflife_s)
            timings["retarget"] = _lap(clock)
        else:
            world = self.capture_size_world()
            baked = output.assemble(db, sim, self.skeleton, world, request.match.halflife_s, continued)
            timings["pose"] = _lap(clock)
        yield 0.2
        if request.use_foot_locking and self.retarget is None:
            clock = time.perf_counter()
            # Continuing animation before Frame Start: the lock eases in from its pose there.
            ease_in_s = footlock.CONTINUE_EASE_IN_S if continued is not None else 0.0
            baked = footlock.lock_feet(db, baked, self.skeleton, world, ease_in_s=ease_in_s)
            timings["foot_locking"] = _lap(clock)
            yield 0.4
        if self.retarget is None and self.object_scale != 1.0:
            baked = replace(baked, world_positions=core_retarget.scaled_about(baked.world_positions, self.start[0],
                                                                         self.object_scale))
        clock = time.perf_counter()
        keyed = self.keyed_motion(baked)
        figures = self.figures(keyed)
        timings["figures"] = _lap(clock)
        yield 0.5
        action = None
        if request.write_action:
            clock = time.perf_counter()
            rotations, location = keyed.rotations, keyed.root_location
            name = f"{request.target.name}_{request.path_object.name}_MotionMatching"
            writing = action_writer.write_action_steps(request.target, name, self.keyed_names(), rotations,
                                                       location, request.frame_start, switches=self.switches())
            try:
                while True:
                    yield 0.5 + 0.5 * next(writing)
            except StopIteration as done:
                action = done.value
            finally:
                writing.close()      # closed early (Esc): the writer removes its action
            figures["keyed_frames"] = len(rotations)
            timings["write"] = _lap(clock)
        timings["total"] = sum(timings.values())
        unfinished = unfinished_warning(sim, figures, self.max_duration_s, request.match.max_duration_s > 0)
        if unfinished:
            self.warnings.append(unfinished)
        result = BakeResult(action=action, figures=figures, path=self.path, simulation=sim, baked=baked, keyed=keyed,
                            hips_trajectory=baked.world_positions[:, self.hips_index()], timings_s=dict(timings),
                            warnings=tuple(self.warnings), network_source=self.network_source)
        if action is not None:
            _results.clear()                 # only the latest bake is drawn
            _results[action.name] = result
        self.result = result
        yield 1.0

    def keyed_names(self):
        """The bones the bake keys, the one that gets the location first."""
        if self.retarget is None:
            return list(self.db.bone_names)
        return retarget.keyed_names(self.retarget)

    def switches(self):
        """Custom properties held over the action (FK switches of a Rigify rig)."""
        return () if self.retarget is None else retarget.switches(self.request.target)

    def hips_index(self):
        """Index of the hips in BakedMotion.world_positions (the target's own on a retarget)."""
        return self.db.roles["hips"] if self.retarget is None else 0

    def keyed_motion(self, baked):
        """The BakedMotion the action holds, as Blender will show it: the channels of `baked`
        (at the database rate) resampled to the scene's frame rate (what the writer keys),
        posed on the target in world space (its object matrix; a retarget by its keyed
        bones). Rows are the nearest database frame's."""
        fps = self.request.scene_fps
        rotations, location = sampling.resample_channels(baked.rotations, baked.root_location, baked.fps, fps)
        rows = np.asarray(baked.rows)[np.minimum(np.rint(np.arange(len(rotations)) * baked.fps / fps).astype(int),
                                                 len(baked.rows) - 1)]
        if self.retarget is not None:
            return self.retarget.posed(rotations, location, rows, fps)
        grot, gpos = fk.to_world(self.world, *fk.forward(self.skeleton, rotations, location))
        return output.BakedMotion(fps, rotations, location, grot, gpos, rows)

    def figures(self, keyed, skip_s=1.0):
        """core.metrics.bake_metrics of the bake as keyed (keyed_motion: world metres, the
        scene's frame rate, the drawn path; path errors after skip_s), measured on the
        target's own bones."""
        db, sim = self.db, self.simulation
        # Sliding is measured at the toe tips (the toe bones' tails), which touch the floor.
        if self.retarget is None:
            toes = self.skeleton.scaled(fk.world_scale(self.world)).tails(keyed.world_rotations,
                                                                         keyed.world_positions)[
                :, [db.roles["left_toe"], db.roles["right_toe"]]]
            scale = self.object_scale
        else:
            toes = retarget.toe_tips(self.retarget, keyed)
            scale = self.retarget.scale
        # The simulation's progress and heading at the keyed frames (the database rate -> the scene's).
        frames = np.arange(len(keyed.rotations)) * sim.fps / keyed.fps
        steps = np.arange(len(sim.rows))
        progress = np.interp(frames, steps, np.asarray(sim.path_s)) * scale
        heading = np.interp(frames, steps, np.unwrap(np.asarray(sim.root_heading)))
        hips = self.hips_index()
        figures = metrics.bake_metrics(self.path, keyed.world_positions[:, hips], toes,
                                       keyed.world_positions, hips, heading,
                                       len(sim.transitions), keyed.fps, skip_s=skip_s, progress=progress)
        figures["arrived"] = bool(sim.arrived)
        figures["capped"] = bool(sim.capped)
        figures["end_reason"] = sim.end_reason
        figures["max_duration_s"] = float(sim.max_duration_s)
        figures["stall_recoveries"] = int(sim.stall_recoveries)
        figures["facing_fell_back"] = getattr(self, "facing_fell_back", "")    # marks baked facing the path
        figures["frames"] = len(sim.rows)
        return figures


END_REASONS = {
    'cap': "it stopped at the {how}{cap:.0f} s cap",
    'walked_past_end': "it walked past the path's end without stopping",
    'arrival_timeout': "it did not settle at the path's end in time",
}


def unfinished_warning(sim, figures, max_duration_s, cap_set):
    """The warning for a bake that did not reach the path's end (its end distance and
    why), or None when it arrived."""
    if sim.arrived:
        return None
    reason = END_REASONS.get(sim.end_reason, "it stopped before the path's end").format(
        cap=max_duration_s, how="Max Length " if cap_set else "automatic ")
    fix = (" (raise Max Length, or set it to 0 for automatic)" if cap_set else " (set a longer Max Length)") \
        if sim.end_reason == 'cap' else ""
    return f"The bake did not reach the path's end: {reason}{fix}, {figures['end_distance_m']:.2f} m from it"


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
