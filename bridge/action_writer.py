"""Writing baked channels as a new slotted action (Blender 5.0), keyed with foreach_set."""

import numpy as np
import bpy

from ..core import quat
from . import compat

LINEAR = 1  # enum index of 'LINEAR' in keyframe interpolation


def unique_action_name(base):
    name, n = base, 1
    while name in bpy.data.actions:
        n += 1
        name = f"{base}.{n:03d}"
    return name


def rotation_channels(pose_bone, rotations):
    """(data path suffix, values (T, K)) for a bone's rotation mode from quaternions (T, 4)."""
    mode = pose_bone.rotation_mode
    if mode == 'QUATERNION':
        return "rotation_quaternion", quat.unroll(rotations, axis=0)
    if mode == 'AXIS_ANGLE':
        q = quat.abs(rotations)
        v = quat.to_scaled_angle_axis(q)
        angle = np.linalg.norm(v, axis=-1, keepdims=True)
        axis = np.where(angle > 1e-9, v / np.maximum(angle, 1e-9), [0.0, 1.0, 0.0])
        return "rotation_axis_angle", np.concatenate([angle, axis], axis=-1)
    euler = quat.to_euler(rotations, mode)
    return "rotation_euler", np.unwrap(euler, axis=0)  # continuous angles: no 360 degree flips


KEY_ATTRIBUTES = (("co", 2, np.float32), ("interpolation", 1, np.int32), ("handle_left_type", 1, np.int32),
                  ("handle_right_type", 1, np.int32), ("handle_left", 2, np.float32), ("handle_right", 2, np.float32))


def _key(channelbag, data_path, index, group, frames, values, earlier=None):
    """A new F-curve of LINEAR keys (frames, values); `earlier` (keys_before: the previous
    action's keys of this channel before the first frame) goes first, as it was."""
    fc = compat.new_fcurve(channelbag, data_path, index=index, group_name=group)
    k = 0 if earlier is None else len(earlier["co"])
    fc.keyframe_points.add(k + len(frames))
    co = np.empty((k + len(frames), 2), dtype=np.float32)
    co[k:, 0], co[k:, 1] = frames, values
    interpolation = np.full(k + len(frames), LINEAR, dtype=np.int32)
    if k:
        co[:k] = earlier["co"]
        interpolation[:k] = earlier["interpolation"]
    fc.keyframe_points.foreach_set("co", co.ravel())
    fc.keyframe_points.foreach_set("interpolation", interpolation)
    if k:
        for name, width, dtype in KEY_ATTRIBUTES[2:]:
            values_all = np.empty(len(co) * width, dtype)
            fc.keyframe_points.foreach_get(name, values_all)
            values_all[:k * width] = earlier[name].ravel()
            fc.keyframe_points.foreach_set(name, values_all)
    fc.update()


def keys_before(channelbag, frame):
    """{(data path, index): {attribute: (K, ...) array}} of the keys before `frame` in a
    channel bag (the action a bake replaces), and the channel's group name under 'group'."""
    out = {}
    for fc in (channelbag.fcurves if channelbag is not None else ()):
        n = len(fc.keyframe_points)
        co = np.empty(2 * n, np.float32)
        fc.keyframe_points.foreach_get("co", co)
        keep = co[0::2] < frame - 1e-3
        if not np.any(keep):
            continue
        keys = {}
        for name, width, dtype in KEY_ATTRIBUTES:
            values = np.empty(n * width, dtype)
            fc.keyframe_points.foreach_get(name, values)
            keys[name] = values.reshape(n, width)[keep] if width > 1 else values[keep]
        keys["group"] = fc.group.name if fc.group is not None else ""
        out[fc.data_path, fc.array_index] = keys
    return out


def write_action(ob, name, bone_names, rotations, root_location, frame_start, switches=()):
    """Create a new action on armature `ob` with keys on every frame (write_action_steps
    run to the end); returns the new action."""
    steps = write_action_steps(ob, name, bone_names, rotations, root_location, frame_start, switches)
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return done.value


def old_bag(ad):
    """The channel bag of the action and slot assigned in animation data `ad`, or None."""
    action, slot = ad.action, ad.action_slot
    if action is None:
        return None
    slot = slot if slot is not None else next(iter(action.slots), None)
    if slot is None or not action.layers or not action.layers[0].strips:
        return None
    return action.layers[0].strips[0].channelbag(slot)


def write_action_steps(ob, name, bone_names, rotations, root_location, frame_start, switches=()):
    """Create a new action on armature `ob` with keys on every frame, as a generator that
    yields the fraction of the bones written (a modal operator steps it).

    rotations (T, B, 4) for `bone_names`, root_location (T, 3) for bone_names[0];
    switches: (bone, custom property, value) held at that value over the action (a rig's
    IK/FK switch, for example). The previous action is kept with a fake user. If writing
    fails, or the generator is closed before its end (Esc), the new action is removed and
    the old one restored. Returns (StopIteration.value) the new action.
    """
    had_animation_data = ob.animation_data is not None
    ad = ob.animation_data_create()
    old_action, old_slot = ad.action, ad.action_slot
    # Keys before Frame Start stay as they were: the bake continues the animation there.
    earlier_all = keys_before(old_bag(ad), frame_start)
    earlier = dict(earlier_all)
    action = bpy.data.actions.new(unique_action_name(name))
    written = False
    try:
        slot = action.slots.new(id_type='OBJECT', name=ob.name)
        strip = action.layers.new("Motion Matching").strips.new(type='KEYFRAME')
        bag = strip.channelbag(slot, ensure=True)
        frames = frame_start + np.arange(len(rotations), dtype=np.float64)
        for i, bone in enumerate(bone_names):
            pb = ob.pose.bones[bone]
            base = f'pose.bones["{bpy.utils.escape_identifier(bone)}"]'
            suffix, values = rotation_channels(pb, rotations[:, i])
            for k in range(values.shape[1]):
                _key(bag, f"{base}.{suffix}", k, bone, frames, values[:, k], earlier.pop((f"{base}.{suffix}", k), None))
            yield (i + 1) / (len(bone_names) + 1)
        root = bone_names[0]
        base = f'pose.bones["{bpy.utils.escape_identifier(root)}"]'
        for k in range(3):
            _key(bag, f"{base}.location", k, root, frames, root_location[:, k],
                 earlier.pop((f"{base}.location", k), None))
        for bone, prop, value in switches:
            path = f'pose.bones["{bpy.utils.escape_identifier(bone)}"]["{bpy.utils.escape_identifier(prop)}"]'
            _key(bag, path, 0, bone, frames[[0, -1]], np.full(2, value), earlier.pop((path, 0), None))
        for (path, index), keys in earlier.items():      # channels the bake does not key: as they were
            _key(bag, path, index, keys["group"], np.zeros(0), np.zeros(0), keys)
        action.frame_range = (min(frames[0], min((k["co"][0, 0] for k in earlier_all.values()), default=frames[0])),
                              frames[-1])
        action.use_frame_range = False
        if old_action is not None:
            old_action.use_fake_user = True
        ad.action = action
        ad.action_slot = slot
        written = True
    finally:
        if not written:            # whatever failed, nothing half-written stays behind
            bpy.data.actions.remove(action)
            ad.action = old_action
            if old_action is not None and old_slot is not None:
                ad.action_slot = old_slot
            if not had_animation_data:
                ob.animation_data_clear()
    return action
