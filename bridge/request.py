# SPDX-License-Identifier: GPL-3.0-or-later
"""One bake request in, one bake result out.

The bake operator, the batch bake, the benchmarks and the tests all turn scene settings
into a frozen `BakeRequest` (`from_scene`), hand it to `bridge.bake` and read the
`BakeResult` it returns, as glTF-IO's operator builds `export_settings` once and hands
it to the exporter. Units are converted here, once: every field is in SI units (or
radians) and every mode is explicit.
"""

from dataclasses import dataclass, field, replace
from typing import Optional

import numpy as np

from ..core import defaults, variation
from ..core.marks import GAITS, Mark
from ..core.matching import MatchSettings
from . import retarget
from .frame import frame_set

FACING_MODES = ('PACE', 'TANGENT')
SPEED_MODES = ('DRAWN', 'CONSTANT')


@dataclass(frozen=True)
class BakeRequest:
    """Everything a bake needs, read from the scene once.

    scene: the scene the bake runs in (its frames pose the target's start).
    target, path_object: the armature to key and the Grease Pencil or curve object.
    target_world: (4, 4) the target's world matrix as evaluated when the request was read
        (world_matrix), None without a target.
    database_key: the cache key of the built database (scene.motion_matching.database_key).
    frame_start: first keyed frame; scene_fps: the frame rate keys are written at.
    facing: 'PACE' (pace network) or 'TANGENT' (path tangent).
    speed_mode: 'DRAWN' or 'CONSTANT'; speed_m_s; drawn_speed_scale.
    pace_untimed: an untimed stroke takes the pace network's speed before corners
        (PACE with DRAWN speed).
    match: the matcher's settings (re-join mode and range, search, corrections, cap).
    use_foot_locking: pin planted feet with two-bone IK.
    cache_dir: where databases and trained pace networks are cached (None: memory only).
    bone_map: (role, bone name) pairs set by hand for the database's clips (Bone Roles);
        the other roles are found by name.
    target_bone_map: (role, bone name) pairs set by hand on the target's Bone Map
        (bridge.retarget); reference_frame: the target frame used as its reference pose,
        None for its rest pose.
    max_start_distance_m: a character farther than this from the path's start is refused.
    marks: the path object's marks (core.marks.Mark records, in the panel's order).
    ground_object, ground_collection: the mesh object and the collection of meshes the
        character walks on (bridge.ground; both None: the flat floor z = 0).
    seed: the performer's variation seed (core.variation; 0: none, the scene's single bake).
        from_scene reads it once into match.variation_seed (the search bias) and scales
        speed_m_s and drawn_speed_scale by its speed factor (within +-5%).
    write_action: False simulates, poses and measures without keying (benchmarks).
    record: keep every query and future trajectory the matcher built (benchmarks).
    """
    scene: object
    target: object
    path_object: object
    database_key: str
    frame_start: int = defaults.FRAME_START
    scene_fps: float = 24.0
    facing: str = defaults.FACING
    speed_mode: str = defaults.SPEED_MODE
    speed_m_s: float = defaults.SPEED_M_S
    drawn_speed_scale: float = defaults.DRAWN_SPEED_SCALE
    pace_untimed: bool = True
    match: MatchSettings = field(default_factory=MatchSettings)
    use_foot_locking: bool = defaults.USE_FOOT_LOCKING
    cache_dir: Optional[str] = None
    bone_map: tuple = ()
    target_bone_map: tuple = ()
    reference_frame: Optional[int] = None
    max_start_distance_m: float = defaults.MAX_START_DISTANCE_M
    marks: tuple = ()
    ground_object: object = None
    ground_collection: object = None
    seed: int = 0
    write_action: bool = True
    record: bool = False
    target_world: Optional[np.ndarray] = field(default=None, compare=False)

    def but(self, **changes):
        """A copy with some fields changed (the request itself is frozen)."""
        return replace(self, **changes)


@dataclass(frozen=True)
class BakeResult:
    """What one bake produced.

    action: the new action (None when the request did not write one).
    figures: core.metrics.bake_metrics figures plus arrived, capped, keyed_frames.
    path: the core Path as baked (clamped speeds, pacing and arrival): the one the
        matcher followed and the figures were measured against.
    simulation: the core.matching.Simulation (rows, root transforms, progress).
    baked: the core.output.BakedMotion at the database rate, after foot locking.
    keyed: the core.output.BakedMotion the action holds: at the scene's frame rate, posed on
        the target in world space as Blender shows it (the figures are measured on it).
    hips_trajectory: (T, 3) world hips positions at the database rate.
    timings_s: seconds per stage: prepare, ground (sampling it, with a ground), simulate,
        pose, then foot_locking (a rig keyed directly) or retarget (transfer and feet of a
        retargeted one), figures, write, total.
    warnings: messages the user should see (cache, network fallback, cap, ...).
    network_source: 'trained' or 'shipped' for PACE bakes, else None.
    """
    action: object
    figures: dict
    path: object
    simulation: object
    baked: object
    hips_trajectory: np.ndarray
    timings_s: dict
    keyed: object = None
    warnings: tuple = ()
    network_source: Optional[str] = None

    @staticmethod
    def end_reason_text(end_reason):
        """Why a bake that did not arrive stopped (figures['end_reason']), as the Results show it."""
        return END_REASONS.get(end_reason, END_REASON_OTHER)[0]

    def with_unfinished_warning(self, max_duration_s, cap_set):
        """This result, with a warning when it did not reach the path's end (its end distance
        and why; max_duration_s: the cap it ran under, cap_set: Max Length set by hand)."""
        if self.figures["arrived"]:
            return self
        end_reason = self.figures["end_reason"]
        reason = END_REASONS.get(end_reason, END_REASON_OTHER)[1].format(
            cap=max_duration_s, how="Max Length " if cap_set else "automatic ")
        fix = (" (raise Max Length, or set it to 0 for automatic)" if cap_set else " (set a longer Max Length)") \
            if end_reason == 'cap' else ""
        warning = (f"The bake did not reach the path's end: {reason}{fix}, "
                   f"{self.figures['end_distance_m']:.2f} m from it")
        return replace(self, warnings=(*self.warnings, warning))

    @staticmethod
    def figure_rows(figures, fps):
        """[(label, text)] of the figures a bake keyed (keyed_frames, path_error_mean_m,
        path_error_max_m, foot_sliding_m_s, transitions_per_s, end_distance_m; then
        end_reason and arrived, facing_fell_back where present) at `fps` frames per second:
        the Results panel's rows, the batch bake's report and the operator's line."""
        seconds = figures["keyed_frames"] / fps if fps > 0 else 0.0
        rows = [
            ("Length", f"{figures['keyed_frames']} frames ({seconds:.1f} s)"),
            ("Path Error", f"mean {figures['path_error_mean_m']:.2f} m, max {figures['path_error_max_m']:.2f} m"),
            ("Foot Sliding", f"{figures['foot_sliding_m_s'] * 100.0:.1f} cm/s"),
            ("Transitions", f"{figures['transitions_per_s']:.2f} per second"),
            ("End Distance", f"{figures['end_distance_m']:.2f} m"),
        ]
        if figures.get("end_reason"):          # (none for a bake saved before the row existed)
            rows.append(("Arrived", "yes" if figures["arrived"] else
                         f"no: {BakeResult.end_reason_text(figures['end_reason'])}"))
        if figures.get("facing_fell_back"):
            rows.append(("Facing", f"along the path at {figures['facing_fell_back']}: the clips could not keep "
                                   f"its target"))
        return rows

    def summary(self, fps):
        """One line of the keyed result: its action, the seconds the bake took, its figures."""
        rows = dict(self.figure_rows(self.figures, fps))
        return (f"'{self.action.name}': {rows['Length']}, {self.timings_s['total']:.1f} s to bake; path error "
                f"{rows['Path Error']}; foot sliding {rows['Foot Sliding']}; transitions {rows['Transitions']}")


# end reason (core.matching.Simulation.end_reason) -> (the Results' text, the warning's, which
# formats {how}: 'Max Length ' or 'automatic ', and {cap}: the cap in seconds)
END_REASONS = {
    'cap': ("stopped at the Max Length cap", "it stopped at the {how}{cap:.0f} s cap"),
    'walked_past_end': ("walked past the end", "it walked past the path's end without stopping"),
    'arrival_timeout': ("did not settle at the end", "it did not settle at the path's end in time"),
}
END_REASON_OTHER = ("stopped before the end", "it stopped before the path's end")


def world_matrix(ob):
    """(4, 4) the object's world matrix as evaluated now (ob.matrix_world is stale after a
    script sets its location, rotation or scale until the depsgraph is evaluated; one
    evaluation, tens of ms)."""
    import bpy
    return np.array(ob.evaluated_get(bpy.context.evaluated_depsgraph_get()).matrix_world)


def match_settings(settings):
    """core MatchSettings from scene.motion_matching (degrees to radians here, once)."""
    return MatchSettings(
        search_interval_s=settings.search_interval, transition_margin=settings.transition_margin,
        halflife_s=settings.inertialize_halflife, max_correction_speed_m_s=settings.max_correction_speed,
        max_correction_turn_rad_s=float(np.radians(settings.max_correction_turn)),
        trajectory_mode=settings.trajectory_mode, blend_range_s=settings.blend_range,
        max_duration_s=settings.max_duration)


def bone_map(settings):
    """(role, bone) pairs the user set by hand in the Database panel: its Bone Roles fields
    (core.body_map.CAPTURE_ROLE_PROPERTIES)."""
    from ..core.body_map import CAPTURE_ROLE_PROPERTIES
    return tuple(sorted((role, getattr(settings, prop)) for role, prop in CAPTURE_ROLE_PROPERTIES.items()
                        if getattr(settings, prop)))


def _action_curves(ob):
    """The F-curves of the object's own action (its slot's), or ()."""
    ad = ob.animation_data
    action = ad.action if ad is not None else None
    if action is None:
        return ()
    curves = getattr(action, "fcurves", None) if not getattr(action, "layers", None) else None
    if curves is None:
        slot = ad.action_slot if ad.action_slot is not None else next(iter(action.slots), None)
        if slot is None or not action.layers or not action.layers[0].strips:
            return ()
        bag = action.layers[0].strips[0].channelbag(slot)
        curves = bag.fcurves if bag is not None else ()
    return curves


def _location_curves(ob):
    """{axis: FCurve} of the object's own action's 'location' channels (its slot's)."""
    return {fc.array_index: fc for fc in _action_curves(ob) if fc.data_path == "location" and not fc.mute}


TRACK_MAX_FRAMES = 20_000       # a moving facing target is sampled at most this many frames after Frame Start
TRACK_MIN_S = 10.0              # a target moved by a parent, constraint, driver or NLA is read at least this
                                # long after Frame Start (to the scene's End or the last timing mark if later)


def _is_simple(ob):
    """True for an object that only its own action can move (no parent, constraints, NLA or drivers)."""
    ad = ob.animation_data
    return (ob.parent is None and not len(ob.constraints)
            and (ad is None or (not len(ad.nla_tracks) and not len(ad.drivers))))


def _simple_curves(ob):
    """The location F-curves of an object moved only by its own action's keys, else {}."""
    return _location_curves(ob) if _is_simple(ob) else {}


def _animated(ob):
    """True when the object's or its data's animation (action, drivers, NLA) can change it."""
    data = getattr(ob, "data", None)
    for ad in (ob.animation_data, getattr(data, "animation_data", None)):
        if ad is not None and (ad.action is not None or len(ad.drivers) or len(ad.nla_tracks)):
            return True
    return False


def _constraints(ob):
    """The object's unmuted constraints, and an armature's pose bones' (a child of a bone
    or a constraint on one follows them)."""
    bones = ob.pose.bones if ob.type == 'ARMATURE' and ob.pose is not None else ()
    return [c for owner in (ob, *bones) for c in owner.constraints if not c.mute]


def can_move(ob, _seen=None):
    """True when something can move `ob` over the frames: an object of its parent chain
    with animation (its own or its data's action, drivers or NLA), or a constraint on the
    chain whose target can move (a Transform Cache constraint always can). Conservative:
    True may still mean a standing object (the sampling then finds it standing)."""
    seen = set() if _seen is None else _seen
    o = ob
    while o is not None and o.as_pointer() not in seen:
        seen.add(o.as_pointer())
        if _animated(o):
            return True
        for c in _constraints(o):
            if c.type == 'TRANSFORM_CACHE':
                return True
            targets = [getattr(c, "target", None), getattr(c, "pole_target", None)]
            targets += [t.target for t in getattr(c, "targets", ())]
            if any(t is not None and can_move(t, seen) for t in targets):
                return True
        o = o.parent
    return False


TRANSFORM_PATHS = ("location", "delta_location", "rotation_euler", "delta_rotation_euler", "rotation_quaternion",
                   "delta_rotation_quaternion", "rotation_axis_angle", "scale", "delta_scale")


def _keyed_chain(ob):
    """[(object, {(data path, index): FCurve}), ...] from `ob` up its parent chain when only
    the chain's own actions' transform keys move it (object parents; no constraints, NLA
    or drivers on the chain), else None (the scene must be evaluated)."""
    chain, o = [], ob
    while o is not None:
        ad = o.animation_data
        if len(o.constraints) or (ad is not None and (len(ad.nla_tracks) or len(ad.drivers))) \
                or (o.parent is not None and o.parent_type != 'OBJECT'):
            return None
        chain.append((o, {(fc.data_path, fc.array_index): fc for fc in _action_curves(o)
                          if fc.data_path in TRANSFORM_PATHS and not fc.mute}))
        o = o.parent
    return chain


def _local_matrix(o, curves, frame):
    """mathutils 4x4 of an object's own transform at `frame`, as Blender composes it
    (BKE_object_to_mat4): delta rotation after rotation, scale times delta scale, location
    plus delta location; keyed channels from `curves`, the others as they are."""
    import mathutils

    def value(path):
        return [curves[path, i].evaluate(frame) if (path, i) in curves else v for i, v in enumerate(getattr(o, path))]
    mode = o.rotation_mode
    if mode == 'QUATERNION':
        rotation = mathutils.Quaternion(value("rotation_quaternion")).normalized().to_matrix()
        delta = mathutils.Quaternion(value("delta_rotation_quaternion")).normalized().to_matrix()
    elif mode == 'AXIS_ANGLE':
        angle, *axis = value("rotation_axis_angle")
        axis = mathutils.Vector(axis)
        rotation = mathutils.Matrix.Rotation(angle, 3, axis.normalized()) if axis.length > 1e-12 else \
            mathutils.Matrix.Identity(3)
        delta = mathutils.Matrix.Identity(3)
    else:
        rotation = mathutils.Euler(value("rotation_euler"), mode).to_matrix()
        delta = mathutils.Euler(value("delta_rotation_euler"), mode).to_matrix()
    scale = [a * b for a, b in zip(value("scale"), value("delta_scale"))]
    m = (delta @ rotation @ mathutils.Matrix.Diagonal(scale)).to_4x4()
    m.translation = [a + b for a, b in zip(value("location"), value("delta_location"))]
    return m


def _keyed_chain_xy(chain, frames):
    """(F, 2) world ground positions of the chain's first object at `frames` from its keys:
    each child's world matrix is its parent's @ its parent inverse @ its own (Blender's
    object parenting)."""
    xy = np.empty((len(frames), 2))
    for i, f in enumerate(frames):
        (root, curves), *children = reversed(chain)
        m = _local_matrix(root, curves, float(f))
        for o, curves in children:
            m = m @ o.matrix_parent_inverse @ _local_matrix(o, curves, float(f))
        xy[i] = m.translation[:2]
    return xy


def ground_xy_moved(ob, scene, frames):
    """(F, 2) world ground positions of an object that can move (can_move) at `frames`:
    from the keys of a chain of keyed parents (_keyed_chain), else by evaluating the scene
    at each frame (ground_xy_sampled)."""
    chain = _keyed_chain(ob)
    return _keyed_chain_xy(chain, frames) if chain is not None else ground_xy_sampled(ob, scene, frames)


def _moved(ob):
    """True for an object read over the frames by ground_xy_moved: not simple (its own
    location keys), and something can move it (can_move)."""
    return not _is_simple(ob) and can_move(ob)


def ground_xy_sampled(ob, scene, frames):
    """(F, 2) world ground positions of `ob` at scene `frames` (F,), by evaluating the scene
    at each (frame_set) and reading the evaluated object (the originals are only updated
    for the window's scene); the scene's current frame and subframe are restored after.
    The depsgraph handlers do not run for frame changes (the frame-change ones do)."""
    import bpy
    view_layer = bpy.context.view_layer if bpy.context.scene == scene else scene.view_layers[0]
    xy = np.empty((len(frames), 2))
    with frame_set(scene):
        for i, f in enumerate(frames):
            scene.frame_set(int(f))
            xy[i] = ob.evaluated_get(view_layer.depsgraph).matrix_world.translation[:2]
    return xy


def track_frames(scene, frame_start, scene_fps, last_frame=0):
    """(F,) the scene frames a sampled target is read at: Frame Start to the scene's End,
    at least TRACK_MIN_S after Frame Start and up to last_frame (a timing mark's), at most
    TRACK_MAX_FRAMES after Frame Start."""
    end = max(scene.frame_end, frame_start + int(np.ceil(TRACK_MIN_S * scene_fps)), last_frame)
    return np.arange(frame_start, min(end, frame_start + TRACK_MAX_FRAMES) + 1)


def _track(frames, xy, frame_start, scene_fps):
    """((seconds from Frame Start, x, y), ...) of positions xy (F, 2) at frames (F,), or ()
    when they stand still."""
    if np.ptp(xy, axis=0).max() < 1e-6:
        return ()
    times = (frames - frame_start) / scene_fps
    return tuple((float(t), float(x), float(y)) for t, (x, y) in zip(times, xy))


def ground_track(ob, frame_start, scene_fps):
    """((seconds from Frame Start, x, y), ...) of an object moved by its own location keys
    (see ground_xy_at), once per scene frame from Frame Start to its last key (it stays
    there after); () for one that does not move after Frame Start. (One moved by a parent,
    constraint, driver or NLA: facing_target_ground.)"""
    curves = _simple_curves(ob)
    last = max((fc.keyframe_points[-1].co[0] for fc in curves.values() if len(fc.keyframe_points)), default=None)
    if last is None or last <= frame_start:
        return ()
    frames = np.arange(frame_start, min(int(np.ceil(last)), frame_start + TRACK_MAX_FRAMES) + 1)
    xy = np.array([ground_xy_at(ob, int(f), curves) for f in frames])
    return _track(frames, xy, frame_start, scene_fps)


def _scene(scene):
    import bpy
    return scene if scene is not None else bpy.context.scene


def ground_xy_at(ob, frame, curves=None):
    """An object's world ground position (x, y) at scene `frame`, whatever the scene's
    current frame: an object moved by its own action's location keys (no parent, no
    constraints, no NLA or drivers) is read from its F-curves at `frame`; any other object
    that nothing moves (not can_move) where it is (its world matrix). (One moved by a
    parent, constraint, driver or NLA: facing_target_ground.)"""
    curves = _simple_curves(ob) if curves is None else curves
    if not curves:
        return tuple(float(v) for v in ob.matrix_world.translation[:2])
    return tuple((float(curves[i].evaluate(frame)) if i in curves else float(ob.location[i]))
                 + float(ob.delta_location[i]) for i in (0, 1))


def facing_target_ground(ob, frame_start, scene_fps, scene=None, last_frame=0):
    """(ground position (x, y) at Frame Start, track (ground_track)) of a facing target; one
    that can move (can_move) is read once per frame for both (ground_xy_moved)."""
    if not _moved(ob):
        return ground_xy_at(ob, frame_start), ground_track(ob, frame_start, scene_fps)
    frames = track_frames(_scene(scene), frame_start, scene_fps, last_frame)
    xy = ground_xy_moved(ob, _scene(scene), frames)
    return (float(xy[0, 0]), float(xy[0, 1])), _track(frames, xy, frame_start, scene_fps)


def marks_of(path_object, frame_start, scene_fps, scene=None, sample=False):
    """The marks of a path object (path_object.motion_matching_marks) as core Mark records
    in list order; a facing target's ground position is read at scene frame `frame_start`
    (where the bake starts), see ground_xy_at, and a moving one's at each frame after it
    (facing_target_ground, scene_fps: frames per second). With `sample` (the bake's
    request, from_scene), a target moved by a parent, constraint, driver or NLA of a
    'TARGET' mark is read at each frame of `scene` (default: the context's), once per
    target (ground_xy_moved); without (a draw callback or a depsgraph handler must not
    change the frame) it is read where it is now."""
    if path_object is None or not hasattr(path_object, "motion_matching_marks"):
        return ()
    last_frame = max((int(m.frame) for m in path_object.motion_matching_marks), default=0)
    grounds, marks = {}, []
    for number, m in enumerate(path_object.motion_matching_marks, start=1):
        target = m.facing_target
        gait = m.gait.strip() or 'AUTO'
        if target is None:
            ground = (None, ())
        elif (m.facing_mode != 'TARGET' or not sample) and _moved(target):     # where it is now
            ground = (tuple(float(v) for v in target.matrix_world.translation[:2]), ())
        else:
            key = target.as_pointer()
            if key not in grounds:
                grounds[key] = facing_target_ground(target, frame_start, scene_fps, scene, last_frame)
            ground = grounds[key]
        marks.append(Mark(
            number=number, distance_m=float(m.distance), frame=int(m.frame), hold_s=float(m.hold),
            gait=gait.upper() if gait.upper() in GAITS else gait, facing_mode=m.facing_mode,
            facing_target=target.name if target is not None else '',
            facing_target_xy=ground[0], facing_target_track=ground[1],
            facing_angle_rad=float(m.facing_angle)))
    return tuple(marks)


def from_scene(scene, cache_dir=None, **changes):
    """The BakeRequest of `scene.motion_matching`; fields named in `changes` replace the
    scene's (pace_untimed follows the facing and speed mode unless given)."""
    s = scene.motion_matching
    fields = dict(
        scene=scene, target=s.target, path_object=s.path, database_key=s.database_key, frame_start=s.frame_start,
        scene_fps=scene.render.fps / scene.render.fps_base, facing=s.direction_mode, speed_mode=s.speed_mode,
        speed_m_s=s.speed, drawn_speed_scale=s.drawn_speed_scale, match=match_settings(s),
        use_foot_locking=s.use_foot_locking, cache_dir=cache_dir, bone_map=bone_map(s),
        ground_object=s.ground_object, ground_collection=s.ground_collection)
    fields.update(changes)
    fields.update(varied(fields))
    fields.setdefault("pace_untimed", fields["facing"] == 'PACE' and fields["speed_mode"] == 'DRAWN')
    fields.setdefault("marks", marks_of(fields["path_object"], fields["frame_start"], fields["scene_fps"],
                                        fields["scene"], sample=True))
    target = fields["target"]
    if target is not None and "target_world" not in fields:
        fields["target_world"] = world_matrix(target)
    if target is not None and target.type == 'ARMATURE':
        fields.setdefault("target_bone_map", tuple(sorted(retarget.stored_map(target).items())))
        fields.setdefault("reference_frame", retarget.reference_frame(target))
    return BakeRequest(**fields)


def varied(fields):
    """The fields a non-zero seed changes (none for seed 0): the seed into the matcher's
    settings, the speed and drawn speed scale times its factor (core.variation)."""
    seed = fields.get("seed", 0)
    if not seed:
        return {}
    factor = variation.speed_factor(seed)
    return dict(match=replace(fields["match"], variation_seed=seed), speed_m_s=fields["speed_m_s"] * factor,
                drawn_speed_scale=fields["drawn_speed_scale"] * factor)


def performer_changes(path_object):
    """The BakeRequest fields a path's performer (path_object.motion_matching_performer,
    properties.MOTION_MATCHING_Performer) sets over the scene's: its target, the path and
    its seed, then its speed settings (mode, speed, drawn speed scale) unless its Speed is 'SCENE',
    and its facing unless its Facing is 'SCENE'."""
    performer = path_object.motion_matching_performer
    changes = dict(target=performer.target, path_object=path_object, seed=performer.seed)
    if performer.speed_mode != 'SCENE':
        changes.update(speed_mode=performer.speed_mode, speed_m_s=performer.speed,
                       drawn_speed_scale=performer.drawn_speed_scale)
    if performer.facing != 'SCENE':
        changes["facing"] = performer.facing
    return changes


def for_performer(scene, path_object, cache_dir=None, **changes):
    """The BakeRequest of the performer on `path_object`: from_scene with the performer's
    fields (performer_changes) over the scene's; fields in `changes` replace both."""
    return from_scene(scene, cache_dir, **{**performer_changes(path_object), **changes})
