"""The baked pose: database frames along a Simulation, with transitions inertialized.

At a jump the offset between the pose we were about to play and the new one decays with
a critically damped spring (Holden's inertialization), so the output never pops and never
cross-fades two animations into a ghost. Offsets live on each bone's rotation relative to
the character's root frame (not on local rotations): clips whose bones differ in roll
(mirrored copies of captured, slightly asymmetric rest poses) then blend without their
children swinging. Vectorised per segment between jumps.
"""

import numpy as np

from . import fk, quat
from .skeleton import Skeleton
from .spring import decay_spring_damper_exact

# The offset from the pose the character already has (animation before the bake) decays
# this much slower than a transition's: it may be as large as a jump's, and the join is
# measured against the continued clip's own accelerations, which a 0.1 s decay exceeds.
START_HALFLIFE_SCALE = 4.0


def _next_rows(db, rows):
    """Row after each row inside its clip (the last frame of a clip maps to itself)."""
    nxt = rows + 1
    return np.where(nxt < db.clip_starts[db.clip_index[rows] + 1], nxt, rows)


def _prev_rows(db, rows):
    prv = rows - 1
    return np.where(prv >= db.clip_starts[db.clip_index[rows]], prv, rows)


class PoseSpace:
    """Root-relative global bone rotations of database rows, and back to local rotations."""

    def __init__(self, db):
        self.db = db
        self.skeleton = Skeleton(db.bone_names, db.parents, db.rest)
        self.rest_rot, _ = fk.rest_locals(self.skeleton)

    def globals(self, rows):
        """(len, B, 4) rotations relative to the root frame (bone 0: db.bone0_rotation)."""
        db = self.db
        local = db.rotations[rows].astype(np.float64)
        g = np.empty_like(local)
        g[:, 0] = db.bone0_rotation[rows]
        for i in range(1, len(db.parents)):
            g[:, i] = quat.mul(self._base(g, i), local[:, i])
        return g

    def _base(self, g, i):
        """Rotation bone i has with a local rotation of identity: its parent's rotation
        times its rest offset (the rest alone for an extra root)."""
        p = self.db.parents[i]
        if p < 0:
            return np.broadcast_to(self.rest_rot[i], g[:, i].shape)
        return quat.mul(g[:, p], self.rest_rot[i])

    def locals(self, g):
        """Local pose-bone rotations (T, B, 4) from root-relative rotations (bone 0 left as
        its relative rotation expressed against the rest: the caller places it in the world)."""
        out = np.empty_like(g)
        out[:, 0] = quat.mul(quat.inv(self.rest_rot[0]), g[:, 0])
        for i in range(1, len(self.db.parents)):
            out[:, i] = quat.mul(quat.inv(self._base(g, i)), g[:, i])
        return out

    def velocities(self, rows):
        """Root-relative rotations (K, B, 4), angular velocities (K, B, 3) rad/s and root
        bone velocities (K, 3) m/s of rows (K,), from their neighbours within the clip,
        with one forward-kinematics pass."""
        db = self.db
        k = len(rows)
        a, b = _prev_rows(db, rows), _next_rows(db, rows)
        g = self.globals(np.concatenate([rows, a, b]))
        span = np.maximum(b - a, 1) / db.fps
        # The shortest turn: a bone whose rotation passes its half turn flips its quaternion
        # sign between neighbouring frames (rests far from the capture's, an FBX import's).
        w = quat.to_scaled_angle_axis(quat.abs(quat.mul(g[2 * k:], quat.inv(g[k:2 * k])))) / span[:, None, None]
        v = (db.bone0_position[b] - db.bone0_position[a]) / span[:, None]
        return g[:k], w, v


def inertialized_pose(db, rows, transitions, halflife_s, velocity_weight=1.0, start=None):
    """Local rotations (T, B, 4), root bone relative position (T, 3) and rotation (T, 4).

    rows: (T,) database rows per frame; transitions: frames where rows jump.
    velocity_weight: share of the velocity difference at a jump the offset carries
    (1: Holden's inertialization, continuous velocity; 0: the offset starts flat).
    start: the pose the character already has at frame 0 (animation before the bake), as
    (root-relative rotations (B, 4), their angular velocities (B, 3) rad/s, the root bone's
    relative position (3,) and velocity (3,) m/s): frame 0 starts from it, as a jump does,
    with a START_HALFLIFE_SCALE times longer half-life.
    """
    rows = np.asarray(rows)
    count = len(rows)
    space = PoseSpace(db)
    dt = 1.0 / db.fps
    rot = quat.unroll(space.globals(rows), axis=0)
    pos = db.bone0_position[rows].copy()
    out_rot = rot.copy()
    out_pos = pos.copy()
    starts = [t for t in sorted(set(transitions)) if 0 < t < count]
    bounds = [0] + starts + [count]
    off = (np.zeros(rot.shape[1:-1] + (3,)), np.zeros(rot.shape[1:-1] + (3,)), np.zeros(3), np.zeros(3))
    # Everything the jumps need, in one batch: the frame each jump leaves for (source)
    # and the frame it lands on (destination).
    jumps = np.array(starts, dtype=int)
    src_g, src_w, src_v = space.velocities(_next_rows(db, rows[jumps - 1])) if len(jumps) else (None,) * 3
    dst_g, dst_w, dst_v = space.velocities(rows[jumps]) if len(jumps) else (None,) * 3
    for k in range(len(bounds) - 1):
        a, b = bounds[k], bounds[k + 1]
        if k > 0:
            # Source: what the previous segment would have shown now, its offset included.
            j = k - 1
            elapsed = (a - bounds[k - 1]) * dt
            r, rv = decay_spring_damper_exact(off[0], off[1], halflife_s, elapsed)
            p, pv = decay_spring_damper_exact(off[2], off[3], halflife_s, elapsed)
            src_rot = quat.mul(quat.from_scaled_angle_axis(r), src_g[j])
            src_pos = db.bone0_position[_next_rows(db, rows[a - 1:a])[0]] + p
            off = (quat.to_scaled_angle_axis(quat.abs(quat.mul(src_rot, quat.inv(dst_g[j])))),
                   velocity_weight * (src_w[j] + rv - dst_w[j]),
                   src_pos - db.bone0_position[rows[a]],
                   velocity_weight * (src_v[j] + pv - dst_v[j]))
        t = np.arange(b - a) * dt
        r, _ = decay_spring_damper_exact(off[0][None], off[1][None], halflife_s, t[:, None, None])
        p, _ = decay_spring_damper_exact(off[2][None], off[3][None], halflife_s, t[:, None])
        out_rot[a:b] = quat.mul(quat.from_scaled_angle_axis(r), rot[a:b])
        out_pos[a:b] = pos[a:b] + p
    if start is not None and count:
        out_rot, out_pos = _continued(space, rows, start, out_rot, out_pos, halflife_s * START_HALFLIFE_SCALE,
                                      velocity_weight, dt)
    out_rot = quat.normalize(out_rot)
    return space.locals(out_rot), out_pos, out_rot[:, 0]


def _continued(space, rows, start, out_rot, out_pos, halflife_s, velocity_weight, dt):
    """out_rot (T, B, 4) and out_pos (T, 3) starting from `start` (inertialized_pose): the
    offset from the first frame's pose and velocity to the start's decays over the whole
    bake as one layer of its own, so that jumps soon after the start (each inertialized
    with the short half-life) do not cut it short."""
    first_g, first_w, first_v = space.velocities(rows[:1])
    first = (first_g[0], first_w[0], space.db.bone0_position[rows[0]], first_v[0])
    return with_start_offset(out_rot, out_pos, start, first, halflife_s, velocity_weight, dt)


def with_start_offset(rotations, positions, start, first, halflife_s, velocity_weight, dt):
    """Rotations (T, B, 4) and positions (T, 3) (frames dt seconds apart) moved from their
    first frame's state `first` to `start` by one offset layer: the rotation and position
    offsets and their velocity differences (velocity_weight of them) at frame 0, decaying
    with a critically damped spring of half-life halflife_s. start, first: (rotations
    (B, 4), angular velocities (B, 3) rad/s, position (3,), velocity (3,) per second)."""
    t = np.arange(len(rotations)) * dt
    r, _ = decay_spring_damper_exact(
        quat.to_scaled_angle_axis(quat.abs(quat.mul(start[0], quat.inv(first[0]))))[None],
        velocity_weight * (start[1] - first[1])[None], halflife_s, t[:, None, None])
    p, _ = decay_spring_damper_exact((start[2] - first[2])[None], velocity_weight * (start[3] - first[3])[None],
                                     halflife_s, t[:, None])
    return quat.mul(quat.from_scaled_angle_axis(r), rotations), positions + p


def state_between(rotations, positions, fps):
    """(rotations (B, 4), angular velocities (B, 3) rad/s, position (3,), velocity (3,) per
    second) of the later of two frames fps apart: rotations (2, B, 4), positions (2, 3);
    the velocities between them (inertialized_pose's and continued_channels' start)."""
    w = quat.to_scaled_angle_axis(quat.abs(quat.mul(rotations[1], quat.inv(rotations[0])))) * fps
    return rotations[1], w, positions[1], (positions[1] - positions[0]) * fps


def continued_channels(rotations, location, start, fps, halflife_s, velocity_weight=1.0):
    """Pose-bone rotations (T, K, 4) and root location (T, 3) of a bake at `fps` that starts
    from `start`: the same channels' state where the animation before the bake leaves off
    (state_between of its last two frames). As inertialized_pose's start: one offset layer
    from the bake's first frame (its velocity that of frames 0 to 1) to `start`, decaying
    with a START_HALFLIFE_SCALE times longer half-life than halflife_s. Each bone keeps the
    quaternion sign of `start` (keys interpolated across the join do not flip)."""
    rotations = np.asarray(rotations, dtype=np.float64)
    location = np.asarray(location, dtype=np.float64)
    if len(rotations) < 2:
        return rotations.copy(), location.copy()
    _, w, _, v = state_between(rotations[:2], location[:2], fps)
    first = (rotations[0], w, location[0], v)
    out_rot, out_loc = with_start_offset(rotations, location, start, first, halflife_s * START_HALFLIFE_SCALE,
                                         velocity_weight, 1.0 / fps)
    out_rot = quat.unroll(quat.normalize(out_rot), axis=0)
    flip = np.sum(out_rot[0] * start[0], axis=-1) < 0.0
    out_rot[:, flip] *= -1.0
    return out_rot, out_loc
