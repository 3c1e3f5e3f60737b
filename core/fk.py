"""Forward and inverse kinematics for Blender pose bones, vectorised over frames.

Blender's pose-bone chain (BLENDER_NOTES 2.3), with R_i the rest matrix (armature space):
    root:  Pose_i = R_i . T(loc) . R(q_i)
    child: Pose_i = Pose_parent . (R_parent^-1 . R_i) . T(loc_i) . R(q_i)
Rotations are quaternions (w, x, y, z). The root bone carries a location (root_location);
other bones only where `locations` are given (a BVH with position channels on every joint,
read before the skeleton is rooted at its hips: core.clip.body_rooted). Bone scale is 1.
"""

import numpy as np

from . import quat


def rest_locals(skeleton):
    """Per bone, the rest transform relative to the parent: (B, 4) rotations, (B, 3) offsets."""
    rest = skeleton.rest
    local_rot = quat.from_matrix(rest[:, :3, :3])
    local_pos = rest[:, :3, 3].copy()
    child = np.flatnonzero(np.asarray(skeleton.parents) >= 0)
    if len(child):   # all bones at once (the database build calls this per clip)
        m = np.linalg.inv(rest[np.asarray(skeleton.parents)[child]]) @ rest[child]
        local_rot[child] = quat.from_matrix(m[:, :3, :3])
        local_pos[child] = m[:, :3, 3]
    return local_rot, local_pos


def forward(skeleton, rotations, root_location, local_rest=None, locations=None):
    """Armature-space bone rotations and head positions.

    rotations: (F, B, 4) pose-bone quaternions; root_location: (F, 3) pose-bone location of
    the root bone (bone 0); locations: None, or (F, B, 3) pose-bone locations of every
    bone (bone 0's replaced by root_location). Returns (global_rot (F, B, 4), global_pos
    (F, B, 3)).
    """
    rest_rot, rest_pos = local_rest if local_rest is not None else rest_locals(skeleton)
    frames, bones = rotations.shape[:2]
    grot = np.empty((frames, bones, 4))
    gpos = np.empty((frames, bones, 3))
    for i, parent in enumerate(skeleton.parents):
        if parent < 0:
            grot[:, i] = quat.mul(rest_rot[i], rotations[:, i])
            loc = root_location if i == 0 else (np.zeros((frames, 3)) if locations is None else locations[:, i])
            gpos[:, i] = rest_pos[i] + quat.mul_vec(np.broadcast_to(rest_rot[i], (frames, 4)), loc)
        else:
            grot[:, i] = quat.mul(quat.mul(grot[:, parent], rest_rot[i]), rotations[:, i])
            offset = np.broadcast_to(rest_pos[i], (frames, 3))
            if locations is not None:
                offset = offset + quat.mul_vec(np.broadcast_to(rest_rot[i], (frames, 4)), locations[:, i])
            gpos[:, i] = gpos[:, parent] + quat.mul_vec(grot[:, parent], offset)
    return grot, gpos


def inverse(skeleton, global_rot, root_position, local_rest=None):
    """Pose-bone rotations (F, B, 4) and root location (F, 3) that give these armature-space
    rotations (F, B, 4) and root head position (F, 3): the inverse of `forward`."""
    rest_rot, rest_pos = local_rest if local_rest is not None else rest_locals(skeleton)
    rotations = np.empty_like(global_rot)
    for i, parent in enumerate(skeleton.parents):
        base = rest_rot[i] if parent < 0 else quat.mul(global_rot[:, parent], rest_rot[i])
        rotations[:, i] = quat.mul(quat.inv(base), global_rot[:, i])
    root_location = quat.mul_vec(quat.inv(rest_rot[0]), root_position - rest_pos[0])
    return rotations, root_location


def world_scale(matrix_world):
    """The uniform scale (float) of an object's world matrix (4, 4)."""
    return float(np.cbrt(np.linalg.det(np.asarray(matrix_world, dtype=np.float64)[:3, :3])))


def locations_of(skeleton, global_rot, global_pos, local_rest=None):
    """(F, B, 3) pose-bone locations that put every bone's head at global_pos (F, B, 3)
    under these armature-space rotations (F, B, 4): `forward`'s `locations`."""
    rest_rot, rest_pos = local_rest if local_rest is not None else rest_locals(skeleton)
    out = np.empty(global_pos.shape)
    for i, parent in enumerate(skeleton.parents):
        if parent < 0:
            offset = global_pos[:, i] - rest_pos[i]
        else:
            offset = quat.mul_vec(quat.inv(global_rot[:, parent]), global_pos[:, i] - global_pos[:, parent]) - rest_pos[i]
        out[:, i] = quat.mul_vec(np.broadcast_to(quat.inv(rest_rot[i]), offset.shape[:-1] + (4,)), offset)
    return out


def to_world(matrix_world, global_rot, global_pos):
    """Apply an object's world matrix (4, 4) (rotation and translation, uniform scale)."""
    m = np.asarray(matrix_world, dtype=np.float64)
    scale = world_scale(m)
    rot = quat.from_matrix(m[:3, :3] / scale)
    return quat.mul(rot, global_rot), global_pos @ m[:3, :3].T + m[:3, 3]
