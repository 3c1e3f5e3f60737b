"""Foot locking: planted toes stay where they landed (two-bone leg IK), released smoothly."""

from dataclasses import dataclass, replace

import numpy as np
from scipy.ndimage import maximum_filter1d

from . import defaults, fk, ground_contact, ik, quat
from .output import BakedMotion
from .sampling import gaussian_smooth

UNLOCK_RADIUS_M = 0.6       # a toe dragged farther than this from its lock is let go
HEIGHT_SMOOTHING_FRAMES = 2.0  # Gaussian sigma: the source height steps where the bake jumps
OFFSET_SMOOTHING_FRAMES = 1.5  # Gaussian sigma of the lock's correction: locks blend in and out
HEIGHT_CORRECTION_SMOOTHING_FRAMES = 0.8  # ...and of its height part (kept short: toes keep their height)
STAND_CLIP_FRACTION = 0.9    # a clip standing this much of its frames is a captured stand
STAND_BLEND_FRAMES = 4.0     # Gaussian sigma: standing toes go onto the captured stand's floor over this
HIPS_DROP_MAX_M = 0.06         # the hips go down at most this much so that planted feet reach the floor
HIPS_DROP_SMOOTHING_FRAMES = 3.0  # Gaussian sigma of that drop (it eases in and out)
HIPS_SHIFT_MAX_M = 0.25        # the body moves at most this far (all passes together) toward an
                               # out-of-reach planted foot
HIPS_SHIFT_SMOOTHING_FRAMES = 3.0  # Gaussian sigma of that move
# (a larger share carries the move on from step to step: the body then sits ahead of or
# behind the matched root along the whole walk, and misses timing marks by that much)
LANDING_FOLLOWS_SHIFT = 0.25  # a foot lands this share of the body's move toward the last plant along
# (running, the whole move: a run's legs have no reach to spare for a landing left behind,
# and the foot's stretch to it is a pop; its plants are short, so the move is not carried far)
LANDING_FOLLOWS_SHIFT_RUNNING = 1.0
LANDING_SHARE_SMOOTHING_FRAMES = 3.0  # Gaussian sigma of the share's change between walking and running
HEEL_RAISE_MAX_DEG = 35.0      # a planted foot turns at most this much about its toe tip (heel up)
HEEL_RAISE_SMOOTHING_FRAMES = 1.5  # Gaussian sigma of that turn
KNEE_POLE_SMOOTHING_FRAMES = 2.0  # Gaussian sigma of the knee's direction (see _knee_pole)
KNEE_POLE_MIN_M = 0.03         # the knee's direction points at least this far toward the foot's
HIPS_SHIFT_PASSES = 3          # the locks move with the body: solved again this many times
CONTINUE_EASE_IN_S = 0.5       # continuing animation before the bake: the lock eases in over this


@dataclass(frozen=True)
class FootLockSettings:
    """The shape of the lock, for lock_feet; the defaults are the constants above (and
    core.ik's soft reach and blend-in). A comparison (benchmarks/bench_shot_review.py's
    lock before issue 17) passes other values."""
    soft_reach_m: float = ik.SOFT_REACH_M            # the last this much of a leg's reach eases in
    lock_blend_in_s: float = ik.LOCK_BLEND_IN_S      # a lock takes hold over this much of a contact's start
    offset_smoothing_frames: float = OFFSET_SMOOTHING_FRAMES
    height_correction_smoothing_frames: float = HEIGHT_CORRECTION_SMOOTHING_FRAMES
    hips_drop_max_m: float = HIPS_DROP_MAX_M
    stand_clip_fraction: float = STAND_CLIP_FRACTION   # over 1: no captured stand (no floor re-base)
    hips_shift_max_m: float = HIPS_SHIFT_MAX_M
    heel_raise_max_deg: float = HEEL_RAISE_MAX_DEG


def leg_chain(skeleton, roles, side):
    """(upleg, knee, foot, toe) bone indices of one leg, or None when the chain is not direct."""
    upleg, foot, toe = roles[f"{side}_thigh"], roles[f"{side}_foot"], roles[f"{side}_toe"]
    knee = skeleton.parents[foot]
    if knee < 0 or skeleton.parents[knee] != upleg:
        return None
    return upleg, knee, foot, toe


def _stand_planted_heights(db, stand_clip_fraction=STAND_CLIP_FRACTION):
    """(C,) median planted toe height (db.toe_height over db.contacts) of each clip, and the
    planted toe heights of the captured stands (the clips standing over stand_clip_fraction
    of their frames; core.gait) in one array (empty without any)."""
    from . import gait
    clips = len(db.clip_names)
    medians = np.zeros(clips)
    standing = [np.zeros(0)]
    for c in range(clips):
        rows = slice(db.clip_starts[c], db.clip_starts[c + 1])
        planted = db.toe_height[rows][db.contacts[rows]]
        medians[c] = np.median(planted) if planted.size else np.nan
        if np.mean(db.gait[rows] == gait.STAND) >= stand_clip_fraction and planted.size:
            standing.append(planted)
    return medians, np.concatenate(standing)


def stand_toe_height_m(db):
    """How high (m) the captured stand's planted toe tips are above its floor (median of the
    standing clips' planted toe heights), or None when the database has no standing clip."""
    _, standing = _stand_planted_heights(db)
    return float(np.median(standing)) if standing.size else None


def planted_height_offsets(db, stand_clip_fraction=STAND_CLIP_FRACTION):
    """(C,) metres to take off each clip's toe heights (db.toe_height) so that its planted
    toes (median over its contact frames) stand as high as in the captured stand
    (stand_toe_height_m): every clip's floor is estimated from its own toes, and a walk's
    estimate lies lower than its planted toes. Zeros when the database has no standing clip
    (no clip standing stand_clip_fraction of its frames)."""
    medians, standing = _stand_planted_heights(db, stand_clip_fraction)
    if not standing.size:
        return np.zeros(len(medians))
    return np.nan_to_num(medians - float(np.median(standing)))


def _reach_m(gpos, upleg, knee, foot, soft_m):
    """(F,) how far the ankle may be from the hip joint with the leg short of its soft
    reach (the last soft_m metres of its reach)."""
    return (np.linalg.norm(gpos[:, knee] - gpos[:, upleg], axis=1) + np.linalg.norm(
        gpos[:, foot] - gpos[:, knee], axis=1)) - ik.REACH_MARGIN_M - soft_m


def _widest_within(v, frames):
    """v (F, 3): at each frame the longest vector of v within +-frames frames (so that a
    smoothed version still reaches every peak)."""
    out, best = v.copy(), np.linalg.norm(v, axis=1)
    for k in range(1, int(frames) + 1):
        for a, b in ((slice(k, None), slice(None, -k)), (slice(None, -k), slice(k, None))):
            m = np.linalg.norm(v[b], axis=1)
            longer = m > best[a]
            out[a][longer], best[a][longer] = v[b][longer], m[longer]
    return out


def _move_world(gpos, root_location, delta, matrix_world, skeleton):
    """Every bone moved by delta (F, 3) world metres: new world positions and root location."""
    m = np.asarray(matrix_world, np.float64)
    delta_arm = delta @ np.linalg.inv(m)[:3, :3].T
    rest_rot = quat.from_matrix(skeleton.rest[0, :3, :3])
    return gpos + delta[:, None], root_location + quat.mul_vec(quat.inv(rest_rot), delta_arm)


def toe_tip(skeleton, chain, grot, gpos):
    toe = chain[3]
    return skeleton.tail(toe, grot[:, toe], gpos[:, toe])


def _ankle_targets(skeleton, chain, grot, gpos, contact, toe_height, floor_z, dt, release_halflife_s,
                   unlock_radius_m, lock_at, settings, ground=None):
    """(F, 3) where the ankle goes so that the toe tip is held: at its lock (exactly, the
    whole plant, ground plane) while in contact, at the source clip's height always.
    lock_at (F, 3): where a plant starting at each frame locks (the animation's toe tip
    before the body moved toward planted feet, so that moves do not carry on). settings:
    FootLockSettings (the blend-in and the correction's smoothing). ground: a
    core.ground.HeightField (None: the plane z = floor_z): the floor is then the one of
    core.ground_contact.foot_floor under the held tip."""
    upleg, knee, foot, toe = chain
    # Pin the toe tip (what touches the floor); the ankle moves with the tip's correction
    # so the foot keeps its orientation.
    tip = toe_tip(skeleton, chain, grot, gpos)
    targets, _ = ik.foot_lock_targets(tip, contact, dt, release_halflife_s, unlock_radius_m,
                                      blend_in_s=settings.lock_blend_in_s, lock_at=lock_at)
    # The lock holds the tip in place on the ground plane; its height is the one the
    # source clip had (the contact may begin a little above the floor, and blending two
    # clips after a jump would otherwise skim a swinging foot along it).
    if ground is None:
        floor = floor_z
    else:                        # the sole's ball and heel (ankle) moved with the held tip
        held = targets[:, :2] - tip[:, :2]
        sole = (gpos[:, toe, :2] + held, gpos[:, foot, :2] + held)
        floor = ground_contact.foot_floor(ground, targets[:, :2], contact, 1.0 / dt, sole)
    targets[:, 2] = floor + gaussian_smooth(toe_height, HEIGHT_SMOOTHING_FRAMES)
    correction = targets - tip
    # Outside plants the correction is smoothed in time, so that releases blend out over a
    # few frames (the lock's blend-in eases it in); inside, the toe stays exactly where
    # it was planted.
    smooth = gaussian_smooth(correction[:, :2], settings.offset_smoothing_frames)
    correction[:, :2] = np.where(contact[:, None], correction[:, :2], smooth)
    correction[:, 2] = gaussian_smooth(correction[:, 2], settings.height_correction_smoothing_frames)
    return gpos[:, foot] + correction


def _heel_raise(hip, ankle, tip, reach, contact, max_deg):
    """Rotations (F, 4) of a planted foot about its toe tip (F, 3) that bring its ankle
    (F, 3) within reach (F,) of the hip joint (F, 3) where it is not (the heel rises at most
    max_deg, the toe stays), eased in and out; and the ankle so turned (F, 3)."""
    to_hip, to_ankle = hip - tip, ankle - tip
    d, r = np.linalg.norm(to_hip, axis=1), np.linalg.norm(to_ankle, axis=1)
    cos_want = (d ** 2 + r ** 2 - reach ** 2) / np.maximum(2.0 * d * r, 1e-12)
    want = np.arccos(np.clip(cos_want, -1.0, 1.0))
    now = np.arccos(np.clip(np.sum(to_hip * to_ankle, axis=1) / np.maximum(d * r, 1e-12), -1.0, 1.0))
    short = contact & (np.linalg.norm(ankle - hip, axis=1) > reach)
    angle = np.clip(np.where(short, now - want, 0.0), 0.0, np.radians(max_deg))
    if not angle.any():
        return np.tile([1.0, 0.0, 0.0, 0.0], (len(angle), 1)), ankle
    angle = gaussian_smooth(maximum_filter1d(angle, 3), HEEL_RAISE_SMOOTHING_FRAMES)
    axis = np.cross(to_ankle, to_hip)
    axis /= np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-12)
    turn = quat.from_axis_angle(axis, angle)
    return turn, tip + quat.mul_vec(turn, to_ankle)


def _knee_pole(skeleton, gpos, grot, chain):
    """(F, 3) where the knee points: the animation's bend (knee off the hip-ankle line),
    averaged over a few frames, so that a nearly straight leg, whose own bend direction is
    noise, does not flip its knee around when the lock bends it; and never less than
    KNEE_POLE_MIN_M toward where the foot points (a captured leg held straight or a little
    past it would otherwise send the knee backward, in one frame, when the lock bends it)."""
    upleg, knee, foot, toe = chain
    bend = gpos[:, knee] - 0.5 * (gpos[:, upleg] + gpos[:, foot])
    forward = toe_tip(skeleton, chain, grot, gpos) - gpos[:, foot]
    forward[:, 2] = 0.0
    forward /= np.maximum(np.linalg.norm(forward, axis=1, keepdims=True), 1e-9)
    ahead = np.sum(bend * forward, axis=1)
    bend = bend + forward * np.maximum(KNEE_POLE_MIN_M - ahead, 0.0)[:, None]
    return gaussian_smooth(bend, KNEE_POLE_SMOOTHING_FRAMES)


def _hips_shift(gpos, chains, ankle_targets, soft_m, max_m):
    """(F, 3) horizontal world move (at most max_m) of the whole body toward the ankle
    targets its legs cannot reach short of their soft reach (soft_m; the root moves instead
    of a planted foot)."""
    need = np.zeros((len(gpos), 3))
    for chain, target in zip(chains, ankle_targets):
        if chain is None:
            continue
        upleg, knee, foot, _ = chain
        to_target = target - gpos[:, upleg]
        reach = _reach_m(gpos, upleg, knee, foot, soft_m)
        across = np.linalg.norm(to_target[:, :2], axis=1)
        allowed = np.sqrt(np.maximum(reach ** 2 - to_target[:, 2] ** 2, 0.0))
        short = np.maximum(across - allowed, 0.0)
        need[:, :2] += to_target[:, :2] * (short / np.maximum(across, 1e-9))[:, None]
    length = np.linalg.norm(need, axis=1)
    need *= (np.minimum(length, max_m) / np.maximum(length, 1e-12))[:, None]
    if not need.any():
        return need
    return gaussian_smooth(_widest_within(need, 2.0 * HIPS_SHIFT_SMOOTHING_FRAMES), HIPS_SHIFT_SMOOTHING_FRAMES)


def _capped_shift(moved, shift, max_m):
    """shift (F, 3), cut so that the body's whole move (moved + shift) stays within
    max_m of where the animation put it, over all passes together."""
    total = moved + shift
    length = np.linalg.norm(total, axis=1)
    scale = np.minimum(1.0, max_m / np.maximum(length, 1e-12))
    return total * scale[:, None] - moved


def landing_shares(db, rows):
    """(F,) the share of the body's move a landing follows at each frame playing `rows`:
    LANDING_FOLLOWS_SHIFT walking, LANDING_FOLLOWS_SHIFT_RUNNING on running frames
    (db.gait), blended over LANDING_SHARE_SMOOTHING_FRAMES."""
    if not hasattr(db, "gait"):
        return np.full(len(rows), LANDING_FOLLOWS_SHIFT)
    from . import gait
    running = gaussian_smooth((db.gait[rows] == gait.RUN).astype(np.float64), LANDING_SHARE_SMOOTHING_FRAMES)
    return LANDING_FOLLOWS_SHIFT + (LANDING_FOLLOWS_SHIFT_RUNNING - LANDING_FOLLOWS_SHIFT) * running


def lock_feet(db, baked, skeleton, matrix_world, release_halflife_s=defaults.FOOT_RELEASE_HALFLIFE_S,
              unlock_radius_m=UNLOCK_RADIUS_M, floor_z=0.0, ease_in_s=0.0, settings=None, ground=None):
    """BakedMotion with the legs re-solved so toes in contact (db.contacts of the rows
    played) do not slide and every toe tip is as high above the floor (z = floor_z) as in
    the source clip; feet keep their orientation. Where a leg cannot reach its planted
    toe (a root correction or a clip switch moved the body away from it), the body moves
    toward the foot instead of the foot sliding: down (at most hips_drop_max_m) and across
    (at most hips_shift_max_m). ease_in_s: the whole correction (legs, drop, move) grows
    from none at frame 0 to full over this (smoothstep), so that a bake continuing the
    animation before it starts from that animation's pose (CONTINUE_EASE_IN_S). settings:
    FootLockSettings (None: the defaults). ground: a core.ground.HeightField to stand on
    instead of the plane z = floor_z (core.ground_contact: the body moves up from floor_z,
    the floor it was posed on, to the ground under it, each toe tip keeps its clip's height above its foot's floor, planted feet
    tilt to the surface, the hips go down up to GROUND_HIPS_DROP_MAX_M)."""
    settings = settings or FootLockSettings()
    if ground is not None:
        settings = replace(settings, hips_drop_max_m=max(settings.hips_drop_max_m,
                                                         ground_contact.GROUND_HIPS_DROP_MAX_M))
    local_rest = fk.rest_locals(skeleton)
    rotations = baked.rotations.copy()
    # World space, so that the floor is z = floor_z whatever the rig's object transform;
    # local rotations only depend on rotations relative to the parent, unchanged by it.
    grot, gpos = fk.to_world(matrix_world, *fk.forward(skeleton, rotations, baked.root_location, local_rest))
    # Toe tips of world poses: the bone lengths in world metres (an FBX import's bones are
    # in centimetres under an object scale of 0.01).
    skeleton = skeleton.scaled(fk.world_scale(matrix_world))
    contacts = db.contacts[baked.rows]
    dt = 1.0 / baked.fps
    # Toe heights from the data, on one floor for every clip (planted_height_offsets).
    # (A stand-in that carries only roles, contacts and toe heights keeps its heights.)
    toe_height = db.toe_height[baked.rows]
    if all(hasattr(db, name) for name in ("clip_starts", "clip_index", "gait")):
        # Only where the character stands (the standing frames of any clip, eased in and
        # out): walking and running toes keep their clip's heights.
        from . import gait
        standing = gaussian_smooth((db.gait[baked.rows] == gait.STAND).astype(np.float64), STAND_BLEND_FRAMES)
        offset = planted_height_offsets(db, settings.stand_clip_fraction)[db.clip_index[baked.rows]] * standing
        toe_height = np.maximum(toe_height - offset[:, None], 0.0)
    # Where a foot cannot reach its floor height with the leg short of its soft reach limit
    # (a straight standing leg over a clip whose floor is lower), the root moves down
    # instead of the foot hovering.
    drop = np.zeros(len(rotations))
    chains = [leg_chain(skeleton, db.roles, side) for side in ("left", "right")]
    root_location = baked.root_location
    floors = np.full((len(rotations), 2), float(floor_z))
    if ground is not None:
        # The body up to the ground under it (and down where the lower foot stands lower).
        for k, chain in enumerate(chains):
            if chain is not None:
                tip_xy = toe_tip(skeleton, chain, grot, gpos)[:, :2]
                sole = (gpos[:, chain[3], :2], gpos[:, chain[2], :2])
                floors[:, k] = ground_contact.foot_floor(ground, tip_xy, contacts[:, k], baked.fps, sole)
        hips = gpos[:, db.roles.get("hips", 0)]
        up = np.zeros((len(rotations), 3))
        up[:, 2] = ground_contact.hips_ground_offset(ground, hips[:, :2], floors, floor_z, baked.fps)
        gpos, root_location = _move_world(gpos, root_location, up, matrix_world, skeleton)
    for k, chain in enumerate(chains):
        if chain is None:
            continue
        upleg, knee, foot, toe = chain
        tip = skeleton.tail(toe, grot[:, toe], gpos[:, toe])
        want = gpos[:, foot] - gpos[:, upleg]
        want[:, 2] += floors[:, k] + toe_height[:, k] - tip[:, 2]
        reach = _reach_m(gpos, upleg, knee, foot, settings.soft_reach_m)
        across = np.sum(want[:, :2] ** 2, axis=1)
        need = -want[:, 2] - np.sqrt(np.maximum(reach ** 2 - across, 0.0))
        drop = np.maximum(drop, np.clip(need, 0.0, settings.hips_drop_max_m))
    drop = np.minimum(gaussian_smooth(drop, HIPS_DROP_SMOOTHING_FRAMES) * 1.5, settings.hips_drop_max_m) \
        if drop.any() else drop
    if drop.any():
        delta = np.zeros((len(drop), 3))
        delta[:, 2] = -drop
        gpos, root_location = _move_world(gpos, root_location, delta, matrix_world, skeleton)

    landings = [None if chain is None else toe_tip(skeleton, chain, grot, gpos) for chain in chains]

    moved = np.zeros((len(rotations), 3))
    follows = landing_shares(db, baked.rows)

    def ankle_targets():
        return [None if chain is None else _ankle_targets(
            skeleton, chain, grot, gpos, contacts[:, k], toe_height[:, k], floor_z, dt, release_halflife_s,
            unlock_radius_m, landings[k] + follows[:, None] * moved, settings, ground) for k, chain in enumerate(chains)]

    # The body moves toward planted toes its legs cannot reach (solved a few times: each
    # move changes what the legs reach); feet land where the animation puts them.
    targets = ankle_targets()
    max_shift_m = settings.hips_shift_max_m
    for _ in range(HIPS_SHIFT_PASSES if max_shift_m > 0.0 else 0):
        shift = _capped_shift(moved, _hips_shift(gpos, chains, targets, settings.soft_reach_m, max_shift_m),
                              max_shift_m)
        if not shift.any():
            break
        gpos, root_location = _move_world(gpos, root_location, shift, matrix_world, skeleton)
        moved += shift
        targets = ankle_targets()
    for chain, ankle_target in zip(chains, targets):
        if chain is None:
            continue
        upleg, knee, foot, toe = chain
        # What the body's move left out of reach: the heel rises about the planted toe.
        tip_target = ankle_target + toe_tip(skeleton, chain, grot, gpos) - gpos[:, foot]
        tilt = None
        if ground is not None:       # planted on a slope: the foot turns about its toe tip to the surface
            tilt = ground_contact.foot_tilt(ground, tip_target[:, :2], contacts[:, chains.index(chain)])
            ankle_target = tip_target + quat.mul_vec(tilt, ankle_target - tip_target)
        turn, ankle_target = _heel_raise(gpos[:, upleg], ankle_target, tip_target,
                                         _reach_m(gpos, upleg, knee, foot, settings.soft_reach_m),
                                         contacts[:, chains.index(chain)], settings.heel_raise_max_deg)
        new_up, new_knee = ik.two_bone_ik(gpos[:, upleg], gpos[:, knee], gpos[:, foot], ankle_target,
                                          grot[:, upleg], grot[:, knee], pole_dir=_knee_pole(skeleton, gpos, grot, chain),
                                          soft_m=settings.soft_reach_m)
        foot_global = quat.mul(turn, grot[:, foot] if tilt is None else quat.mul(tilt, grot[:, foot]))
        parent_of_up = skeleton.parents[upleg]
        base_up = quat.mul(grot[:, parent_of_up], local_rest[0][upleg]) if parent_of_up >= 0 \
            else np.broadcast_to(local_rest[0][upleg], new_up.shape)
        rotations[:, upleg] = quat.mul(quat.inv(base_up), new_up)
        rotations[:, knee] = quat.mul(quat.inv(quat.mul(new_up, local_rest[0][knee])), new_knee)
        rotations[:, foot] = quat.mul(quat.inv(quat.mul(new_knee, local_rest[0][foot])), foot_global)
    rotations = quat.unroll(quat.normalize(rotations), axis=0)
    if ease_in_s > 0.0:
        rotations, root_location = _eased_in(baked, rotations, root_location, ease_in_s)
    grot_w, positions = fk.to_world(matrix_world, *fk.forward(skeleton, rotations, root_location, local_rest))
    return BakedMotion(baked.fps, rotations, root_location, grot_w, positions, baked.rows)


def _eased_in(baked, rotations, root_location, ease_in_s):
    """Local rotations (F, B, 4) and root location (F, 3) of the lock blended in from the
    unlocked bake (baked) by a smoothstep over ease_in_s seconds from frame 0."""
    u = np.clip(np.arange(len(rotations)) / (ease_in_s * baked.fps), 0.0, 1.0)
    w = u * u * (3.0 - 2.0 * u)
    old = quat.unroll(np.asarray(baked.rotations, np.float64), axis=0)
    old = np.where(np.sum(old * rotations, axis=-1, keepdims=True) < 0.0, -old, old)
    mixed = quat.normalize(old + (rotations - old) * w[:, None, None])
    location = baked.root_location + (root_location - baked.root_location) * w[:, None]
    return quat.unroll(mixed, axis=0), location
