"""From a Simulation to pose-bone channels on a target armature."""

from dataclasses import dataclass

import numpy as np

from . import fk, quat
from .inertialize import inertialized_pose


@dataclass
class BakedMotion:
    """Pose-bone channels per output frame, in the target's bone order.

    rotations (T, B, 4) quaternions; root_location (T, 3) of bone 0; fps of the frames.
    world_rotations (T, B, 4), world_positions (T, B, 3) bones in world space (for metrics
    and foot locking); rows (T,) database rows played.
    """
    fps: float
    rotations: np.ndarray
    root_location: np.ndarray
    world_rotations: np.ndarray
    world_positions: np.ndarray
    rows: np.ndarray


def root_bone_world(root_position, root_heading, rel_position, rel_rotation):
    """World position (T, 3) and rotation (T, 4) of the root bone, from the character's root
    transform (ground positions (T, 2), headings (T,)) and the bone's pose relative to it."""
    yaw = quat.from_angle_z(root_heading)
    ground = np.concatenate([root_position, np.zeros((len(root_position), 1))], axis=1)
    return ground + quat.mul_vec(yaw, rel_position), quat.mul(yaw, rel_rotation)


def target_channels(skeleton, matrix_world, local_rotations, bone0_world_pos, bone0_world_rot):
    """Pose-bone rotations (T, B, 4) and root location (T, 3) for the target skeleton.

    Bone 0 gets the rotation and location that put it at the given world transform; the
    other bones keep their local rotations (the target shares the database's skeleton).
    """
    m = np.asarray(matrix_world, dtype=np.float64)
    scale = np.cbrt(np.linalg.det(m[:3, :3]))
    inv_m = np.linalg.inv(m)
    object_rot = quat.from_matrix(m[:3, :3] / scale)
    arm_pos = bone0_world_pos @ inv_m[:3, :3].T + inv_m[:3, 3]
    arm_rot = quat.mul(quat.inv(object_rot), bone0_world_rot)
    rest_rot = quat.from_matrix(skeleton.rest[0, :3, :3])
    rotations = np.array(local_rotations, dtype=np.float64, copy=True)
    rotations[:, 0] = quat.mul(quat.inv(rest_rot), arm_rot)
    location = quat.mul_vec(quat.inv(rest_rot), arm_pos - skeleton.rest[0, :3, 3])
    return quat.unroll(rotations, axis=0), location


def world_positions(skeleton, matrix_world, rotations, root_location):
    grot, gpos = fk.forward(skeleton, rotations, root_location)
    return fk.to_world(matrix_world, grot, gpos)


def assemble(db, sim, skeleton, matrix_world, halflife_s, start=None):
    """BakedMotion at the database rate for the target skeleton (same bone order as db);
    start: the pose it continues from (core.inertialize.inertialized_pose), or None."""
    local, rel_pos, rel_rot = inertialized_pose(db, sim.rows, sim.transitions, halflife_s, start=start)
    pos, rot = root_bone_world(sim.root_position, sim.root_heading, rel_pos, rel_rot)
    rotations, location = target_channels(skeleton, matrix_world, local, pos, rot)
    world_rot, positions = world_positions(skeleton, matrix_world, rotations, location)
    return BakedMotion(db.fps, rotations, location, world_rot, positions, sim.rows)


def clip_world_pose(db, clip, skeleton, matrix_world=np.eye(4)):
    """World rotations (F, B, 4) and positions (F, B, 3) of database clip `clip` played as
    captured, on `skeleton` (for comparing a bake with its source)."""
    return rows_world_pose(db, np.arange(db.clip_starts[clip], db.clip_starts[clip + 1]), skeleton, matrix_world)


def rows_world_pose(db, rows, skeleton, matrix_world=np.eye(4)):
    """World rotations (F, B, 4) and positions (F, B, 3) of database rows (F,) as captured,
    on `skeleton`."""
    pos, rot = root_bone_world(db.root_position[rows], db.root_heading[rows], db.bone0_position[rows],
                               db.bone0_rotation[rows])
    rotations, location = target_channels(skeleton, matrix_world, db.rotations[rows], pos, rot)
    return world_positions(skeleton, matrix_world, rotations, location)

