"""Rest conversion: the motion of a skeleton that differs from another only in its rest
orientations (each clip of one capture exported to FBX on its own: same bones, hierarchy
and bone lengths, other rolls) put on the other's rest, bone for bone, every bone where
the motion puts it (the database build's clips on its first clip's skeleton).
"""

import numpy as np

from . import fk, ik, quat
from .body_map import MIN_BONE_M
from .retarget import global_pose


def twist_about(q, axis):
    """(..., 4) the twist part of rotations q (..., 4) about unit axes (..., 3) (swing-twist
    decomposition); the identity where q holds no turn about the axis."""
    along = np.sum(q[..., 1:] * axis, axis=-1, keepdims=True) * axis
    twist = np.concatenate([q[..., :1], along], axis=-1)
    norm = np.linalg.norm(twist, axis=-1, keepdims=True)
    return np.where(norm > 1e-9, twist / np.maximum(norm, 1e-12), np.array([1.0, 0.0, 0.0, 0.0]))


def _rest_alignment(reference, r_rot, r_pos, source, s_rot, s_pos):
    """(B, 4) per bone the world rotation that turns the reference's rest onto the source's:
    over its children's offsets (the best rotation, Kabsch, for two or more; the shortest
    arc for one), over its y axis for a leaf. Where one direction is all there is (one
    child, a leaf), the turn about it is the one between the two rests' own axes: each
    clip of a capture exported to FBX alone comes back with its own bone rolls, and a roll
    left to the shortest arc differs from clip to clip (a transition between two clips
    then blends a twist of up to a half turn, which swings the limb below)."""
    y = np.array([0.0, 1.0, 0.0])
    out = ik.minimal_rotation(quat.mul_vec(r_rot, y), quat.mul_vec(s_rot, y))
    axis = quat.mul_vec(s_rot, y)
    for i in range(reference.bone_count):
        children = np.flatnonzero(reference.parents == i)
        a, b = r_pos[children] - r_pos[i], s_pos[children] - s_pos[i]
        keep = np.linalg.norm(a, axis=-1) > MIN_BONE_M
        a, b = a[keep], b[keep]
        if len(a) == 1:
            out[i] = ik.minimal_rotation(a[0] / np.linalg.norm(a[0]), b[0] / np.linalg.norm(b[0]))
            axis[i] = b[0] / np.linalg.norm(b[0])
        elif len(a) >= 2:
            u, _, vt = np.linalg.svd(b.T @ a)
            d = np.sign(np.linalg.det(u @ vt))
            out[i] = quat.from_matrix(u @ np.diag([1.0, 1.0, d]) @ vt)
            axis[i] = 0.0          # fully determined: no twist left to choose
    # The rest's roll: the source rest's turn from the aligned reference rest, about the axis.
    residual = quat.abs(quat.mul(s_rot, quat.inv(quat.mul(out, r_rot))))
    free = np.linalg.norm(axis, axis=-1) > 0.5
    out[free] = quat.mul(twist_about(residual[free], axis[free]), out[free])
    return out


def to_reference_skeleton(source, source_world, rotations, root_location, reference, reference_world):
    """Pose-bone rotations (F, B, 4) and root location (F, 3) on `reference` (armature
    matrix reference_world) that put every bone where the motion (rotations, root_location
    on `source`, whose armature has matrix source_world) puts it: the same machinery as
    Retargeter, bone for bone (both skeletons share bones and hierarchy, rest poses differ:
    core.skeleton.skeleton_difference with rest=False). Each bone follows its source's rotation away from the rest
    pose, turned so that its rest direction is the source's."""
    s_grot, s_gpos = fk.to_world(source_world, *fk.forward(source, rotations, root_location))
    s_rest_rot, s_rest_pos = fk.to_world(source_world, *global_pose(source))
    r_rest_rot, r_rest_pos = fk.to_world(reference_world, *global_pose(reference))
    align = _rest_alignment(reference, r_rest_rot, r_rest_pos, source, s_rest_rot, s_rest_pos)
    offset = quat.mul(align, r_rest_rot)
    world_rot = quat.mul(quat.mul(s_grot, quat.inv(s_rest_rot)), offset)
    m = np.asarray(reference_world, dtype=np.float64)
    scale = np.cbrt(np.linalg.det(m[:3, :3]))
    arm_rot = quat.mul(quat.inv(quat.from_matrix(m[:3, :3] / scale)), world_rot)
    inv_m = np.linalg.inv(m)
    root_arm = s_gpos[:, 0] @ inv_m[:3, :3].T + inv_m[:3, 3]
    out_rot, out_loc = fk.inverse(reference, arm_rot, root_arm)
    return quat.unroll(quat.normalize(out_rot), axis=0), out_loc
