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


def _key(channelbag, data_path, index, group, frames, values):
    fc = compat.new_fcurve(channelbag, data_path, index=index, group_name=group)
    fc.keyframe_points.add(len(frames))
    co = np.empty(2 * len(frames), dtype=np.float32)
    co[0::2] = frames
    co[1::2] = values
    fc.keyframe_points.foreach_set("co", co)
    fc.keyframe_points.foreach_set("interpolation", np.full(len(frames), LINEAR, dtype=np.int32))
    fc.update()


def write_action(ob, name, bone_names, rotations, root_location, frame_start, switches=()):
    """Create a new action on armature `ob` with keys on every frame (write_action_steps
    run to the end); returns the new action."""
    steps = write_action_steps(ob, name, bone_names, rotations, root_location, frame_start, switches)
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return done.value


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
                _key(bag, f"{base}.{suffix}", k, bone, frames, values[:, k])
            yield (i + 1) / (len(bone_names) + 1)
        root = bone_names[0]
        base = f'pose.bones["{bpy.utils.escape_identifier(root)}"]'
        for k in range(3):
            _key(bag, f"{base}.location", k, root, frames, root_location[:, k])
        for bone, prop, value in switches:
            path = f'pose.bones["{bpy.utils.escape_identifier(bone)}"]["{bpy.utils.escape_identifier(prop)}"]'
            _key(bag, path, 0, bone, frames[[0, -1]], np.full(2, value))
        action.frame_range = (frames[0], frames[-1])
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
