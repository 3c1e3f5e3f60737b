"""Left/right mirroring of a clip's poses across its sagittal plane: the plane, the
bone-local reflections that keep bone rolls consistent, the corrections for multi-child
bones, and the mirrored pose sequence (the database build adds every clip's mirror).
"""

import numpy as np

from . import features as feat
from . import fk, quat
from .skeleton import mirror_indices


def mirror_plane(skeleton, roles, global_pos=None):
    """(reflection (3, 3), a point on the plane (3,)): the rest pose's sagittal plane, or
    where the rest pose does not hold the upper legs side by side (a BVH whose bone
    offsets lie along another axis than the limbs': Bandai Namco's), the first pose's of
    global_pos (F, B, 3). Any vertical plane mirrors the motion the same up to a turn about
    the vertical, which the root-relative features and root motion do not see."""
    heads = skeleton.rest[:, :3, 3]
    lateral = heads[roles["left_thigh"]] - heads[roles["right_thigh"]]
    if np.linalg.norm(lateral[:2]) < 0.5 * np.linalg.norm(lateral) and global_pos is not None:
        lateral = global_pos[0, roles["left_thigh"]] - global_pos[0, roles["right_thigh"]]
    lateral = np.array(lateral, dtype=np.float64)
    lateral[2] = 0.0
    if np.linalg.norm(lateral) < 1e-9:
        lateral = np.array([0.0, 1.0, 0.0])
    normal = lateral / np.linalg.norm(lateral)
    return np.eye(3) - 2.0 * np.outer(normal, normal), heads[roles["hips"]]


def _best_rotation(sources, targets):
    """Rotation matrix taking vectors `sources` (K, 3) onto `targets` (K, 3) (Kabsch;
    the shortest arc for a single pair)."""
    if len(sources) == 1:
        a = sources[0] / max(np.linalg.norm(sources[0]), 1e-12)
        b = targets[0] / max(np.linalg.norm(targets[0]), 1e-12)
        axis = np.cross(a, b)
        s, c = np.linalg.norm(axis), float(np.dot(a, b))
        if s < 1e-12:
            return np.eye(3)
        k = axis / s
        kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        return np.eye(3) + s * kx + (1 - c) * kx @ kx
    u, _, vt = np.linalg.svd(sources.T @ targets)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


# Candidate bone-local reflections paired with the armature-space one. Each keeps the bone's
# y axis (towards its child) and flips the local axis that points sideways, so a mirrored
# bone gets the roll its partner would have; which axis that is depends on the rig's rolls.
LOCAL_REFLECTIONS = (np.diag([-1.0, 1.0, 1.0]), np.diag([1.0, 1.0, -1.0]))


def _rotation_angle(a, b):
    """Angles (...,) in radians between rotation matrices a and b (..., 3, 3)."""
    cos = (np.einsum("...ij,...ij->...", a, b) - 1.0) / 2.0
    return np.arccos(np.clip(cos, -1.0, 1.0))


def local_reflections(skeleton, roles, global_rot, global_pos):
    """(B, 3, 3) per bone, the local reflection L for which mirrored rotations M G_p L look
    most like the bone's own rotations over sample poses (global_rot (F, B, 4), global_pos
    (F, B, 3)), M being each frame's own sagittal plane: the roll convention of the rig,
    read from motion rather than from a rest pose that a capture may leave asymmetric."""
    partner = mirror_indices(skeleton.names)
    _, heading = feat.root_frame(global_pos[:, roles["hips"]], global_pos[:, roles["left_thigh"]],
                                 global_pos[:, roles["right_thigh"]])
    unyaw = quat.to_matrix(quat.from_angle_z(-heading))[:, None]
    g = unyaw @ quat.to_matrix(global_rot)          # root-relative: forward +x, left +y
    sagittal = np.diag([1.0, -1.0, 1.0])
    out = np.empty((skeleton.bone_count, 3, 3))
    for b in range(skeleton.bone_count):
        mirrored = sagittal @ g[:, partner[b]]
        errors = [np.mean(_rotation_angle(mirrored @ L, g[:, b])) for L in LOCAL_REFLECTIONS]
        out[b] = LOCAL_REFLECTIONS[int(np.argmin(errors))]
    return out


def mirror_corrections(skeleton, reflections, local_rest):
    """(B, 3, 3) bone-local rotations Q that put every child of a multi-child bone (hips,
    chest) where the mirror of its partner is, although captured rest poses are rarely
    exactly symmetric. Single-child bones point at their child along y and need none."""
    partner = mirror_indices(skeleton.names)
    offsets = local_rest[1]
    corrections = np.tile(np.eye(3), (skeleton.bone_count, 1, 1))
    for b in range(skeleton.bone_count):  # b is the bone written; partner[b] its source
        p = partner[b]
        sources, targets = [], []
        for c in np.flatnonzero(skeleton.parents == b):
            c_src = partner[c]
            if skeleton.parents[c_src] != p or np.linalg.norm(offsets[c]) < 1e-6:
                continue
            sources.append(offsets[c])
            targets.append(reflections[b] @ offsets[c_src])
        if sources:
            corrections[b] = _best_rotation(np.array(sources), np.array(targets))
    return corrections


def mirror_pose(skeleton, roles, rotations, root_location, local_rest, reflections=None):
    """Left/right mirror of a pose sequence across the rest pose's sagittal plane.

    Each bone takes its partner's armature-space rotation G, reflected: M G L Q (M the
    plane's reflection, L from local_reflections, Q from mirror_corrections), so joint
    positions mirror exactly and bone rolls stay consistent with the unmirrored clips.
    Returns (rotations (F, B, 4), root_location (F, 3)) on the same skeleton.
    """
    grot, gpos = fk.forward(skeleton, rotations, root_location, local_rest)
    reflect, centre = mirror_plane(skeleton, roles, gpos)
    if reflections is None:
        reflections = local_reflections(skeleton, roles, grot, gpos)
    corrections = mirror_corrections(skeleton, reflections, local_rest)
    partner = mirror_indices(skeleton.names)
    g = quat.to_matrix(grot[:, partner])
    mirrored = reflect @ g @ (reflections @ corrections)
    root_m = (gpos[:, 0] - centre) @ reflect.T + centre
    return fk.inverse(skeleton, quat.from_matrix(mirrored), root_m, local_rest)
