"""Two-bone IK over frames and foot-lock targets (after Holden's ik_two_bone and foot
locking in orangeduck's Motion-Matching controller).

Positions are world (global) positions (F, 3) in metres, rotations global quaternions
(F, 4) in (w, x, y, z). A child's global position is its parent's plus the parent's global
rotation applied to a fixed local offset, so rotating a bone by R (new = R * old) moves its
children rigidly: new child = parent + R (old child - parent).
"""

import numpy as np

from . import defaults, quat, spring

REACH_MARGIN_M = 0.005          # the chain never quite straightens (knee snap) nor folds fully
SOFT_REACH_M = 0.04             # foot locking: the last this much of the reach eases in (soft limit)
LOCK_BLEND_IN_S = 0.0           # a lock may take hold over this much of a contact's start (foot locking
                                # eases locks in before the contact instead: a blend inside it moves the toe)


def _norm(v):
    return np.linalg.norm(v, axis=-1, keepdims=True)


def _normalize(v, eps):
    return v / np.maximum(_norm(v), eps)


def _dot(a, b):
    return np.sum(a * b, axis=-1, keepdims=True)


def _reject(v, unit):
    """Component of v (..., 3) orthogonal to unit vectors (..., 3)."""
    return v - _dot(v, unit) * unit


def any_perpendicular(u):
    """A unit vector (..., 3) orthogonal to unit vectors u (..., 3)."""
    axis = np.eye(3)[np.argmin(np.abs(u), axis=-1)]
    return _normalize(np.cross(u, axis), 1e-30)


def minimal_rotation(u_from, u_to, eps=1e-12):
    """Shortest-arc quaternions (..., 4) turning unit vectors u_from onto u_to."""
    w = 1.0 + _dot(u_from, u_to)
    q = np.concatenate([w, np.cross(u_from, u_to)], axis=-1)
    opposite = w[..., 0] < eps  # half a turn about any perpendicular axis
    q = np.where(opposite[..., None], np.concatenate([np.zeros_like(w), any_perpendicular(u_from)], -1), q)
    return quat.normalize(q)


def _angle_between(u, v):
    return np.arccos(np.clip(_dot(u, v), -1.0, 1.0))


def _frame_rotation(u_old, n_old, u_new, n_new):
    """Quaternions (..., 4) of the rotation taking orthonormal frame (u_old, n_old) onto (u_new, n_new)."""
    f_old = np.stack([u_old, np.cross(n_old, u_old), n_old], axis=-1)   # columns
    f_new = np.stack([u_new, np.cross(n_new, u_new), n_new], axis=-1)
    return quat.from_matrix(f_new @ np.swapaxes(f_old, -1, -2))


def _same_hemisphere(q, reference):
    return np.where(_dot(q, reference) < 0.0, -q, q)


def soft_reach(distance, reach_max, soft_m):
    """Distances (...) eased into a soft reach limit: unchanged up to reach_max - soft_m,
    then approaching reach_max exponentially, never reaching it (continuous, with a
    continuous first derivative). soft_m <= 0: a hard clamp at reach_max."""
    distance = np.asarray(distance, np.float64)
    if soft_m <= 0.0:
        return np.minimum(distance, reach_max)
    start = reach_max - soft_m
    over = np.maximum(distance - start, 0.0)
    return np.where(distance > start, start + soft_m * (1.0 - np.exp(-over / soft_m)), distance)


def two_bone_ik(root_pos, mid_pos, end_pos, target_pos, root_rot, mid_rot, pole_dir=None,
                margin_m=REACH_MARGIN_M, eps=1e-9, soft_m=0.0):
    """New global rotations (new_root_rot, new_mid_rot) (F, 4) so that the end reaches the target.

    root_pos, mid_pos, end_pos, target_pos: (F, 3) world positions of e.g. UpLeg, Leg (knee),
    Foot and the foot's goal; root_rot, mid_rot: (F, 4) their current global rotations.
    pole_dir: (F, 3) or (3,) world direction the knee should point to (it stays in the plane
    of root, target and pole, on the pole's side); None keeps the current knee direction.
    The target is clamped to the reachable distances [|l1 - l2| + margin_m, l1 + l2 - margin_m]
    and approached along its direction. soft_m > 0: a soft reach limit instead of the hard
    one at full extension (soft_reach): the last soft_m of the reach eases in, so a target
    moving out of reach slows the knee down smoothly instead of snapping it straight. Where a direction is undefined (a straight leg with
    no usable pole), the current chain plane, turned with the leg, is kept.
    The end's own global rotation is the caller's business (recompute its local rotation).
    """
    a, b, c, t = (np.asarray(x, dtype=np.float64) for x in (root_pos, mid_pos, end_pos, target_pos))
    a, b, c, t = np.broadcast_arrays(a, b, c, t)
    root_rot = np.asarray(root_rot, dtype=np.float64)
    mid_rot = np.asarray(mid_rot, dtype=np.float64)

    ab, bc, ac = b - a, c - b, c - a
    l_ab, l_bc = _norm(ab), _norm(bc)
    u_old = _normalize(ac, eps)
    u_old = np.where(_norm(ac) > eps, u_old, _normalize(ab, eps))

    # Reachable target: distance clamped, direction kept (the current one if at the root).
    at = t - a
    d_t = _norm(at)
    u_new = np.where(d_t > eps, at / np.maximum(d_t, eps), u_old)
    lo = np.abs(l_ab - l_bc) + margin_m
    hi = np.maximum(l_ab + l_bc - margin_m, lo)
    l_at = np.clip(soft_reach(d_t, hi, soft_m) if soft_m > 0.0 else d_t, lo, hi)

    # Knee directions (orthogonal to root->end) and chain-plane normals n = u x knee.
    knee_old = _reject(ab, u_old)
    bent_old = _norm(knee_old) > eps * np.maximum(l_ab, eps)
    turned_knee = quat.mul_vec(minimal_rotation(u_old, u_new), knee_old)
    pole = knee_old if pole_dir is None else np.broadcast_to(np.asarray(pole_dir, np.float64), a.shape)
    knee_new = _reject(pole, u_new)
    use_pole = _norm(knee_new) > eps * np.maximum(_norm(pole), eps)
    knee_new = np.where(use_pole, knee_new, _reject(turned_knee, u_new))
    ok_new = _norm(knee_new) > eps * np.maximum(l_ab, eps)
    knee_new = np.where(ok_new, _normalize(knee_new, 1e-300), any_perpendicular(u_new))
    n_new = _normalize(np.cross(u_new, knee_new), 1e-300)
    # A straight chain has no plane of its own: bend it in the new one.
    n_from_new = _reject(n_new, u_old)
    n_from_new = np.where(_norm(n_from_new) > eps, _normalize(n_from_new, 1e-300), any_perpendicular(u_old))
    n_old = np.where(bent_old, _normalize(np.cross(u_old, knee_old), 1e-300), n_from_new)

    # Law of cosines: the angle at the root between root->end and the upper bone, and the
    # knee's inner angle, now and at the target distance.
    safe_ab, safe_bc = np.maximum(l_ab, eps), np.maximum(l_bc, eps)
    root_angle_old = _angle_between(u_old, ab / safe_ab)
    knee_angle_old = _angle_between(-ab / safe_ab, bc / safe_bc)
    root_angle_new = np.arccos(np.clip((l_ab ** 2 + l_at ** 2 - l_bc ** 2) / (2.0 * safe_ab * l_at), -1.0, 1.0))
    knee_angle_new = np.arccos(np.clip((l_ab ** 2 + l_bc ** 2 - l_at ** 2) / (2.0 * safe_ab * safe_bc), -1.0, 1.0))

    # Align the chain's plane with the new one, then bend both bones about its normal.
    align = _frame_rotation(u_old, n_old, u_new, n_new)
    bend_root = quat.from_axis_angle(n_new, (root_angle_new - root_angle_old)[..., 0])
    bend_knee = quat.from_axis_angle(n_new, (knee_angle_new - knee_angle_old)[..., 0])
    root_delta = quat.mul(bend_root, align)
    new_root = quat.normalize(quat.mul(root_delta, root_rot))
    new_mid = quat.normalize(quat.mul(bend_knee, quat.mul(root_delta, mid_rot)))
    return _same_hemisphere(new_root, root_rot), _same_hemisphere(new_mid, mid_rot)


def contact_runs(contact):
    """Half-open frame ranges (K, 2) of the runs of True in contact (F,) bool."""
    c = np.concatenate([[False], np.asarray(contact, bool), [False]])
    edges = np.flatnonzero(c[1:] != c[:-1])
    return edges.reshape(-1, 2)


def blend_in_weights(contact, frames):
    """(F,) weights rising smoothly (smoothstep) from 0 to 1 over the first `frames` frames
    of every run of True in contact, 1 for the rest of the run, 0 outside."""
    contact = np.asarray(contact, bool)
    w = contact.astype(np.float64)
    if frames <= 0:
        return w
    for start, stop in contact_runs(contact):
        k = np.arange(stop - start)
        x = np.clip((k + 1) / (frames + 1), 0.0, 1.0)
        w[start:stop] = x * x * (3.0 - 2.0 * x)
    return w


def foot_lock_targets(positions, contact, dt_s, release_halflife_s=defaults.FOOT_RELEASE_HALFLIFE_S,
                      unlock_radius_m=None, blend_in_s=0.0, lock_at=None):
    """IK targets (F, 3) and weights (F,) that lock a foot (or toe) while in contact.

    positions: (F, 3) the animated (unlocked) world positions, metres; contact: (F,) bool;
    dt_s: seconds per frame. From the first frame of a contact the target stays where the
    foot was shown then (all three coordinates). On release the offset between the lock and
    the animated position, with the velocity it implies (the target leaves at rest), decays
    with a critically damped spring of release_halflife_s: the target is continuous and
    returns to the animated position. unlock_radius_m: release early once the animated foot
    is farther than this from the lock (None: never); it locks again at the next contact.
    weight: 1 while locked, the same spring's decay of 1 after a release, 0 before the first
    contact. A contact that starts while a release is still decaying locks where the target
    is (continuous), and its weight returns to 1 at once. blend_in_s > 0: a lock takes hold
    over that long (blend_in_weights): the target goes from the animated position to the
    lock smoothly, so the foot does not stop dead (nor the knee snap) at a heel strike.
    """
    positions = np.asarray(positions, dtype=np.float64)
    contact = np.asarray(contact, bool)
    n = len(positions)
    targets = positions.copy()
    weight = np.zeros(n)
    velocity = np.zeros_like(positions)
    velocity[1:] = np.diff(positions, axis=0) / dt_s

    release = None   # (frame, offset, offset velocity) of the last release

    def released(frames):
        """Offsets (K, 3) and weights (K,) of the decaying release at frames (K,)."""
        r, off_x, off_v = release
        t_s = ((frames - r) * dt_s)[:, None]
        off, _ = spring.decay_spring_damper_exact(off_x, off_v, release_halflife_s, t_s)
        w, _ = spring.decay_spring_damper_exact(1.0, 0.0, release_halflife_s, t_s[:, 0])
        return off, w

    free_from = 0
    for start, stop in contact_runs(contact):
        if release is not None and start > free_from:
            frames = np.arange(free_from, start)
            off, w = released(frames)
            targets[free_from:start] += off
            weight[free_from:start] = w
        landing = positions[start] if lock_at is None else lock_at[start]
        lock = landing + (released(np.array([start]))[0][0] if release is not None else 0.0)
        if unlock_radius_m is not None:
            far = np.flatnonzero(np.linalg.norm(positions[start:stop] - lock, axis=-1) > unlock_radius_m)
            if len(far):
                stop = start + max(int(far[0]), 1)
        targets[start:stop] = lock
        weight[start:stop] = 1.0
        if stop < n:
            release = (stop, lock - positions[stop], -velocity[stop])
        free_from = stop
    if release is not None and free_from < n:
        frames = np.arange(free_from, n)
        off, w = released(frames)
        targets[free_from:] += off
        weight[free_from:] = w
    blend_frames = int(round(blend_in_s / dt_s))
    if blend_frames > 0:
        locked = weight >= 1.0
        ramp = blend_in_weights(locked, blend_frames)
        targets[locked] = positions[locked] + ramp[locked, None] * (targets[locked] - positions[locked])
        weight[locked] = ramp[locked]
    return targets, weight
