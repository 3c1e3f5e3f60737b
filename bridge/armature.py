"""Armatures and their actions as arrays (reading), without frame_set per frame where the
F-curves suffice (numpy forward kinematics in core.fk)."""

import numpy as np
import bpy

from ..core import fk, gait, quat
from ..core.clip import ClipData, body_rooted
from ..core.errors import MotionMatchingError
from ..core.skeleton import Skeleton
from .frame import frame_set

SOURCE_FPS_PROP = "motion_matching_fps"


class ArmatureError(MotionMatchingError):
    pass


def skeleton_of(ob):
    """Skeleton (names, parents, rest matrices) of an armature object; parents come first."""
    bones = ob.data.bones
    names = [b.name for b in bones]
    lookup = {n: i for i, n in enumerate(names)}
    parents = np.array([lookup[b.parent.name] if b.parent else -1 for b in bones])
    rest = np.empty(len(bones) * 16, dtype=np.float32)
    bones.foreach_get("matrix_local", rest)
    rest = rest.reshape(-1, 4, 4).transpose(0, 2, 1).astype(np.float64)
    lengths = np.array([b.length for b in bones])
    order = _parents_first(parents)
    if not np.array_equal(order, np.arange(len(names))):
        names = [names[i] for i in order]
        inverse = np.argsort(order)
        parents = np.array([inverse[p] if p >= 0 else -1 for p in parents[order]])
        rest = rest[order]
        lengths = lengths[order]
    return Skeleton(names, parents, rest, lengths)


def _parents_first(parents):
    order, seen = [], set()
    def visit(i):
        if i in seen:
            return
        if parents[i] >= 0:
            visit(parents[i])
        seen.add(i)
        order.append(i)
    for i in range(len(parents)):
        visit(i)
    return np.array(order)


def channelbag_of(ob):
    """The channel bag of the object's assigned action slot, or None."""
    ad = ob.animation_data
    if ad is None or ad.action is None:
        return None
    action, slot = ad.action, ad.action_slot
    if slot is None:
        slot = next(iter(action.slots), None)
    if slot is None or not action.layers or not action.layers[0].strips:
        return None
    return action.layers[0].strips[0].channelbag(slot)


def source_fps(ob, scene):
    """The clip's own frame rate: stored by the importer, else the scene's."""
    for owner in (ob, ob.animation_data.action if ob.animation_data else None):
        if owner is not None and SOURCE_FPS_PROP in owner:
            return float(owner[SOURCE_FPS_PROP])
    return scene.render.fps / scene.render.fps_base


def needs_depsgraph(ob):
    """True when numpy FK from the F-curves would not reproduce Blender's pose."""
    if ob.animation_data and (ob.animation_data.drivers or ob.animation_data.nla_tracks):
        if ob.animation_data.drivers or any(not t.mute for t in ob.animation_data.nla_tracks):
            return True
    for pb in ob.pose.bones:
        if pb.constraints or pb.rotation_mode == 'AXIS_ANGLE':
            return True
        bone = pb.bone
        if not bone.use_inherit_rotation or bone.inherit_scale != 'FULL':
            return True
    return False


def _curve_values(fc, frames):
    kp = fc.keyframe_points
    n = len(kp)
    if n == len(frames):
        co = np.empty(2 * n, dtype=np.float32)
        kp.foreach_get("co", co)
        if np.allclose(co[0::2], frames):
            return co[1::2].astype(np.float64)
    return np.array([fc.evaluate(f) for f in frames])


def read_clip(ob, scene, frame_range=None, role_overrides=None):
    """ClipData of an armature's action: (F, B, 4) rotations and (F, 3) root location at the
    action's integer frames, on the skeleton of its body (core.clip.body_rooted: an
    armature whose root is not its hips, the hips role by role_overrides or by name, gives
    its hips and the bones below them, posed where the whole chain puts them). Raises
    ArmatureError when the object cannot be a clip."""
    if ob.type != 'ARMATURE':
        raise ArmatureError(f"'{ob.name}' is a {ob.type.lower()} object, not an armature")
    bag = channelbag_of(ob)
    if bag is None:
        raise ArmatureError(f"Armature '{ob.name}' has no action; import motion onto it or assign one")
    action = ob.animation_data.action
    start, end = frame_range or action.frame_range
    frames = np.arange(int(round(start)), int(round(end)) + 1, dtype=np.float64)
    if len(frames) < 2:
        raise ArmatureError(f"The action '{action.name}' of '{ob.name}' has fewer than 2 frames")
    skeleton = skeleton_of(ob)
    if needs_depsgraph(ob):
        rotations, location, locations = _read_by_frame_set(ob, scene, skeleton, frames)
    else:
        rotations, location, locations = _read_fcurves(ob, bag, skeleton, frames)
    clip = ClipData(name=ob.name, fps=source_fps(ob, scene), skeleton=skeleton, rotations=rotations,
                    root_location=location, matrix_world=np.array(ob.matrix_world, dtype=np.float64),
                    first_frame=int(frames[0]), tags=clip_tags_of(ob), locations=locations)
    return body_rooted(clip, role_overrides)


def clip_tags_of(ob):
    """The gait tags the user gave clip armature `ob` (ob.motion_matching_clip_tags,
    comma-separated); () for the automatic ones (core.gait.clip_tags)."""
    return gait.parse_tags(getattr(ob, "motion_matching_clip_tags", "") or "")


def _read_fcurves(ob, bag, skeleton, frames):
    curves = {(fc.data_path, fc.array_index): fc for fc in bag.fcurves}
    count = len(frames)
    rotations = np.empty((count, skeleton.bone_count, 4))
    for i, name in enumerate(skeleton.names):
        pb = ob.pose.bones[name]
        base = f'pose.bones["{bpy.utils.escape_identifier(name)}"]'
        mode = pb.rotation_mode
        if mode == 'QUATERNION':
            current = np.array(pb.rotation_quaternion)
            values = [curves.get((f"{base}.rotation_quaternion", k)) for k in range(4)]
            rotations[:, i] = np.stack([_curve_values(fc, frames) if fc else np.full(count, current[k])
                                        for k, fc in enumerate(values)], axis=-1)
            rotations[:, i] = quat.normalize(rotations[:, i])
        else:
            current = np.array(pb.rotation_euler)
            values = [curves.get((f"{base}.rotation_euler", k)) for k in range(3)]
            euler = np.stack([_curve_values(fc, frames) if fc else np.full(count, current[k])
                              for k, fc in enumerate(values)], axis=-1)
            rotations[:, i] = quat.from_euler(euler, mode)
    locations = None           # bones other than the root with a location: (F, B, 3)
    for i, name in enumerate(skeleton.names):
        base = f'pose.bones["{bpy.utils.escape_identifier(name)}"].location'
        if i > 0 and not any((base, k) in curves for k in range(3)) and not any(ob.pose.bones[name].location):
            continue
        current = np.array(ob.pose.bones[name].location)
        values = np.stack([_curve_values(curves[(base, k)], frames) if (base, k) in curves else
                           np.full(count, current[k]) for k in range(3)], axis=-1)
        if i == 0:
            location = values
            continue
        if locations is None:
            locations = np.zeros((count, skeleton.bone_count, 3))
        locations[:, i] = values
    if locations is not None:
        locations[:, 0] = location
    return rotations, location, locations


def _read_by_frame_set(ob, scene, skeleton, frames):
    """Fallback for rigs with constraints or drivers: evaluate each frame with the depsgraph."""
    count = len(frames)
    bones = skeleton.bone_count
    matrices = np.empty((count, bones, 4, 4))
    buf = np.empty(bones * 16, dtype=np.float32)
    index = [ob.pose.bones.find(n) for n in skeleton.names]
    with frame_set(scene):
        for k, f in enumerate(frames):
            scene.frame_set(int(f))
            ob.pose.bones.foreach_get("matrix", buf)
            matrices[k] = buf.reshape(-1, 4, 4).transpose(0, 2, 1)[index]
    global_rot = quat.from_matrix(matrices[..., :3, :3])
    rotations, location = fk.inverse(skeleton, global_rot, matrices[:, 0, :3, 3])
    locations = fk.locations_of(skeleton, global_rot, matrices[..., :3, 3])
    locations[:, 0] = location
    # Only where a bone other than the root moves off its rest offset (a BVH's position channels).
    return rotations, location, locations if np.abs(locations[:, 1:]).max(initial=0.0) > 1e-6 else None


def pose_world_positions(ob):
    """(B, 3) world head positions of the current (evaluated) pose, in skeleton order."""
    skeleton_names = skeleton_of(ob).names
    buf = np.empty(len(ob.pose.bones) * 16, dtype=np.float32)
    ob.pose.bones.foreach_get("matrix", buf)
    m = buf.reshape(-1, 4, 4).transpose(0, 2, 1)
    index = [ob.pose.bones.find(n) for n in skeleton_names]
    mw = np.array(ob.matrix_world)
    return m[index, :3, 3] @ mw[:3, :3].T + mw[:3, 3]


def world_heads_at(ob, scene, frame, in_draw=False):
    """((B, 3) world head positions, bone names) of armature `ob` posed at `frame`.

    in_draw: called while the viewport draws, where the frame cannot change: the pose is
    then evaluated from the F-curves with numpy FK when they alone define it, else the
    current pose is used. Otherwise the scene goes to `frame` (and back)."""
    names = skeleton_of(ob).names
    action = ob.animation_data.action if ob.animation_data else None
    if in_draw:
        if action is None or needs_depsgraph(ob):
            return pose_world_positions(ob), names
        clip = read_clip(ob, scene, frame_range=(frame, frame + 1))
        _, positions = fk.forward(clip.skeleton, clip.rotations[:1], clip.root_location[:1])
        matrix = np.array(ob.matrix_world)
        return positions[0] @ matrix[:3, :3].T + matrix[:3, 3], clip.skeleton.names
    with frame_set(scene, frame):
        return pose_world_positions(ob), names
