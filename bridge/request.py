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

from ..core import defaults
from ..core.marks import GAITS, Mark
from ..core.matching import MatchSettings
from . import retarget

FACING_MODES = ('PACE', 'TANGENT')
SPEED_MODES = ('DRAWN', 'CONSTANT')


@dataclass(frozen=True)
class BakeRequest:
    """Everything a bake needs, read from the scene once.

    scene: the scene the bake runs in (its frames pose the target's start).
    target, path_object: the armature to key and the Grease Pencil or curve object.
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
    write_action: bool = True
    record: bool = False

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
    hips_trajectory: (T, 3) world hips positions at the database rate.
    timings_s: seconds per stage: prepare, simulate, pose, foot_locking, figures, write, total.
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
    warnings: tuple = ()
    network_source: Optional[str] = None


def match_settings(settings):
    """core MatchSettings from scene.motion_matching (degrees to radians here, once)."""
    return MatchSettings(
        search_interval_s=settings.search_interval, transition_margin=settings.transition_margin,
        halflife_s=settings.inertialize_halflife, max_correction_speed_m_s=settings.max_correction_speed,
        max_correction_turn_rad_s=float(np.radians(settings.max_correction_turn)),
        trajectory_mode=settings.trajectory_mode, blend_range_s=settings.blend_range,
        max_duration_s=settings.max_duration)


def bone_map(settings):
    """(role, bone) pairs the user set by hand in the Database panel."""
    from ..properties import role_overrides
    return tuple(sorted(role_overrides(settings).items()))


def _location_curves(ob):
    """{axis: FCurve} of the object's own action's 'location' channels (its slot's)."""
    ad = ob.animation_data
    action = ad.action if ad is not None else None
    if action is None:
        return {}
    curves = getattr(action, "fcurves", None) if not getattr(action, "layers", None) else None
    if curves is None:
        slot = ad.action_slot if ad.action_slot is not None else next(iter(action.slots), None)
        if slot is None or not action.layers or not action.layers[0].strips:
            return {}
        bag = action.layers[0].strips[0].channelbag(slot)
        curves = bag.fcurves if bag is not None else ()
    return {fc.array_index: fc for fc in curves if fc.data_path == "location" and not fc.mute}


TRACK_MAX_FRAMES = 20_000       # a moving facing target is sampled at most this many frames after Frame Start


def _simple_curves(ob):
    """The location F-curves of an object moved only by its own action's keys, else {}."""
    ad = ob.animation_data
    simple = (ob.parent is None and not len(ob.constraints)
              and (ad is None or (not len(ad.nla_tracks) and not len(ad.drivers))))
    return _location_curves(ob) if simple else {}


def ground_track(ob, frame_start, scene_fps):
    """((seconds from Frame Start, x, y), ...) of an object moved by its own location keys
    (see ground_xy_at), once per scene frame from Frame Start to its last key (it stays
    there after); () for an object that does not move after Frame Start."""
    curves = _simple_curves(ob)
    last = max((fc.keyframe_points[-1].co[0] for fc in curves.values() if len(fc.keyframe_points)), default=None)
    if last is None or last <= frame_start:
        return ()
    frames = np.arange(frame_start, min(int(np.ceil(last)), frame_start + TRACK_MAX_FRAMES) + 1)
    xy = np.array([ground_xy_at(ob, int(f), curves) for f in frames])
    if np.ptp(xy, axis=0).max() < 1e-6:
        return ()
    times = (frames - frame_start) / scene_fps
    return tuple((float(t), float(x), float(y)) for t, (x, y) in zip(times, xy))


def ground_xy_at(ob, frame, curves=None):
    """An object's world ground position (x, y) at scene `frame`, whatever the scene's
    current frame: an object moved by its own action's location keys (no parent, no
    constraints, no NLA or drivers) is read from its F-curves at `frame`; any other object
    where it is now (its world matrix: a parented, constrained or driven one at the current
    frame)."""
    curves = _simple_curves(ob) if curves is None else curves
    if not curves:
        return tuple(float(v) for v in ob.matrix_world.translation[:2])
    return tuple((float(curves[i].evaluate(frame)) if i in curves else float(ob.location[i]))
                 + float(ob.delta_location[i]) for i in (0, 1))


def marks_of(path_object, frame_start, scene_fps):
    """The marks of a path object (path_object.motion_matching_marks) as core Mark records
    in list order; a facing target's ground position is read at scene frame `frame_start`
    (where the bake starts), see ground_xy_at, and a keyed one's at each frame after it
    (ground_track, scene_fps: frames per second)."""
    if path_object is None or not hasattr(path_object, "motion_matching_marks"):
        return ()
    marks = []
    for number, m in enumerate(path_object.motion_matching_marks, start=1):
        target = m.facing_target
        gait = m.gait.strip() or 'AUTO'
        marks.append(Mark(
            number=number, distance_m=float(m.distance), frame=int(m.frame), hold_s=float(m.hold),
            gait=gait.upper() if gait.upper() in GAITS else gait, facing_mode=m.facing_mode,
            facing_target=target.name if target is not None else '',
            facing_target_xy=None if target is None else ground_xy_at(target, frame_start),
            facing_target_track=() if target is None else ground_track(target, frame_start, scene_fps),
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
        use_foot_locking=s.use_foot_locking, cache_dir=cache_dir, bone_map=bone_map(s))
    fields.update(changes)
    fields.setdefault("pace_untimed", fields["facing"] == 'PACE' and fields["speed_mode"] == 'DRAWN')
    fields.setdefault("marks", marks_of(fields["path_object"], fields["frame_start"], fields["scene_fps"]))
    target = fields["target"]
    if target is not None and target.type == 'ARMATURE':
        fields.setdefault("target_bone_map", tuple(sorted(retarget.stored_map(target).items())))
        fields.setdefault("reference_frame", retarget.reference_frame(target))
    return BakeRequest(**fields)
