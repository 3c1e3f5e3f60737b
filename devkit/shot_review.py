"""Shot review (issue 17): what a supervisor sees that the mean sliding figure hides.

Five measures, computed the same way on a bake (world joint heads and toe tips, read back
from Blender or taken from the BakeResult) and on the source clips (core.output.clip_world_pose),
at 30 Hz:

- knee jerk: 99th percentile of |knee-angle acceleration| (deg/s^2), both knees;
- plant drift: the largest horizontal travel of a toe tip from where a plant began, over
  every plant (the database's contact flags of the rows played), metres;
- standing height: mean toe tip height (m) while the character stands (hips slower than
  STAND_SPEED_M_S for at least STAND_MIN_S);
- longest repeat: the longest stretch (s) over which the pose (joints relative to the hips,
  in the heading frame) repeats an earlier one within REPEAT_TOLERANCE_M, while moving;
- hips dip: hips height median minus minimum (m) over walking frames.
"""

import numpy as np

STAND_SPEED_M_S = 0.15         # hips slower than this (1 s average) count as standing
STAND_MIN_S = 0.3              # ...for at least this long
MOVING_SPEED_M_S = 0.5         # repeats and hips dip count only above this (1 s average)
REPEAT_TOLERANCE_M = 0.004     # two poses closer than this (every joint) are the same
REPEAT_MIN_LAG_S = 0.3         # a pose compared with itself this long ago or earlier
SMOOTH_WINDOW_S = 1.0


def _moving_average(x, n):
    n = max(1, int(n))
    k = np.ones(n) / n
    pad = np.pad(x, (n // 2, n - 1 - n // 2), mode="edge")
    return np.convolve(pad, k, mode="valid")


def hips_speed(hips, fps):
    v = np.linalg.norm(np.gradient(hips[:, :2], axis=0), axis=-1) * fps
    return _moving_average(v, SMOOTH_WINDOW_S * fps)


def knee_angles_deg(heads, roles, knees):
    """(T, 2) inner knee angles, degrees (180 = straight), left and right.
    knees: (left knee index, right knee index)."""
    out = []
    for side, knee in zip(("left", "right"), knees):
        a = heads[:, roles[f"{side}_thigh"]] - heads[:, knee]
        b = heads[:, roles[f"{side}_foot"]] - heads[:, knee]
        cos = np.sum(a * b, -1) / np.maximum(np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1), 1e-12)
        out.append(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
    return np.stack(out, axis=1)


def knee_jerk(angles_deg, fps, mask=None):
    """99th percentile of |angular acceleration| (deg/s^2) of knee angles (T, 2)."""
    if len(angles_deg) < 3:
        return 0.0
    acc = np.abs(angles_deg[2:] - 2 * angles_deg[1:-1] + angles_deg[:-2]) * fps * fps
    if mask is not None:
        acc = acc[mask[1:-1]]
    return float(np.percentile(acc, 99)) if acc.size else 0.0


def runs(flags):
    c = np.concatenate([[False], np.asarray(flags, bool), [False]])
    return np.flatnonzero(c[1:] != c[:-1]).reshape(-1, 2)


def plant_drift(tips, contacts):
    """Largest horizontal travel (m) of a toe tip (T, 2, 3) from where each plant
    (contacts (T, 2) bool) began, and (frame, side) where it happens."""
    best, where = 0.0, (0, 0)
    for k in range(tips.shape[1]):
        for a, b in runs(contacts[:, k]):
            d = np.linalg.norm(tips[a:b, k, :2] - tips[a, k, :2], axis=-1)
            if d.max() > best:
                best, where = float(d.max()), (int(a + d.argmax()), k)
    return best, where


def standing_mask(hips, fps):
    slow = hips_speed(hips, fps) < STAND_SPEED_M_S
    out = np.zeros(len(hips), bool)
    for a, b in runs(slow):
        if b - a >= STAND_MIN_S * fps:
            out[a:b] = True
    return out


def standing_height(tips, hips, fps):
    """Mean toe tip height (m) over standing frames, or None if it never stands."""
    mask = standing_mask(hips, fps)
    return float(tips[mask, :, 2].mean()) if mask.any() else None


def local_pose(heads, roles):
    """(T, B, 3) joints relative to the hips in the hips' heading frame."""
    across = heads[:, roles["right_thigh"], :2] - heads[:, roles["left_thigh"], :2]
    heading = np.arctan2(across[:, 0], -across[:, 1])
    c, s = np.cos(-heading), np.sin(-heading)
    rel = heads - heads[:, roles["hips"]][:, None]
    x = c[:, None] * rel[..., 0] - s[:, None] * rel[..., 1]
    y = s[:, None] * rel[..., 0] + c[:, None] * rel[..., 1]
    return np.stack([x, y, rel[..., 2]], axis=-1)


def longest_repeat_s(heads, roles, fps, moving=None):
    """Longest time (s) over which the pose repeats one at least REPEAT_MIN_LAG_S earlier
    within REPEAT_TOLERANCE_M at every joint (only frames in `moving` count)."""
    pose = local_pose(heads, roles).astype(np.float32)
    t = len(pose)
    if moving is None:
        moving = hips_speed(heads[:, roles["hips"]], fps) > MOVING_SPEED_M_S
    best = 0
    for lag in range(max(1, int(REPEAT_MIN_LAG_S * fps)), t):
        d = np.max(np.abs(pose[lag:] - pose[:-lag]), axis=(1, 2))
        same = (d < REPEAT_TOLERANCE_M) & moving[lag:] & moving[:-lag]
        if same.any():
            r = runs(same)
            best = max(best, int((r[:, 1] - r[:, 0]).max()))
    return best / fps


def hips_dip(hips, fps, moving=None):
    """Hips height median minus minimum (m) over moving frames."""
    if moving is None:
        moving = hips_speed(hips, fps) > MOVING_SPEED_M_S
    if not moving.any():
        return 0.0
    z = hips[moving, 2]
    return float(np.median(z) - z.min())


# --- bake and source -------------------------------------------------------------------

def knee_bones(db):
    return tuple(int(db.parents[db.roles[f"{side}_foot"]]) for side in ("left", "right"))


def _gait_of(db, rows):
    g = db.gait[rows]
    moving = g[g > 0]
    return int(np.bincount(moving, minlength=3).argmax()) if len(moving) else 0


def review(db, heads, tips, rows, fps):
    """The five figures of one bake: heads (T, B, 3) world joint heads, tips (T, 2, 3) toe
    tips, rows (T,) database rows played. Also the gait the bake mostly plays, how many
    frames of running it plays and the worst plant's frame."""
    roles = db.roles
    hips = heads[:, roles["hips"]]
    gaits = db.gait[rows]
    main = _gait_of(db, rows)
    angles = knee_angles_deg(heads, roles, knee_bones(db))
    moving = hips_speed(hips, fps) > MOVING_SPEED_M_S
    drift, where = plant_drift(tips, db.contacts[rows])
    walking = moving & (gaits == 1)
    return dict(gait=main, knee_jerk_deg_s2=knee_jerk(angles, fps, gaits == main if main else None),
                plant_drift_m=drift, plant_drift_frame=where[0],
                standing_height_m=standing_height(tips, hips, fps),
                longest_repeat_s=longest_repeat_s(heads, roles, fps, moving),
                hips_dip_m=hips_dip(hips, fps, walking) if walking.sum() > fps else None,
                run_frames=int(np.count_nonzero(gaits == 2)), frames=len(rows))


def review_source(db, skeleton, core_output):
    """Source-mocap figures (non-mirrored clips, as captured at db.fps), per gait:
    knee jerk (99th percentile over the gait's frames), largest plant drift, longest repeat
    and largest hips dip per clip; standing toe height of the standing clips (toe_height,
    above the clip's floor)."""
    roles = db.roles
    acc = {1: [], 2: []}
    drift = {1: 0.0, 2: 0.0}
    dip = {1: 0.0, 2: 0.0}
    repeat = 0.0
    stand = []
    for c in np.flatnonzero(~db.clip_mirrored):
        rows = np.arange(db.clip_starts[c], db.clip_starts[c + 1])
        grot, gpos = core_output.clip_world_pose(db, c, skeleton)
        tips = skeleton.tails(grot, gpos)[:, [roles["left_toe"], roles["right_toe"]]]
        hips = gpos[:, roles["hips"]]
        gaits = db.gait[rows]
        angles = knee_angles_deg(gpos, roles, knee_bones(db))
        a = np.abs(angles[2:] - 2 * angles[1:-1] + angles[:-2]) * db.fps ** 2
        main = _gait_of(db, rows)
        for g in (1, 2):
            acc[g].append(a[gaits[1:-1] == g].ravel())
        if main:
            drift[main] = max(drift[main], plant_drift(tips, db.contacts[rows])[0])
            walking = (hips_speed(hips, db.fps) > MOVING_SPEED_M_S) & (gaits == main)
            if walking.sum() > db.fps:
                dip[main] = max(dip[main], hips_dip(hips, db.fps, walking))
        repeat = max(repeat, longest_repeat_s(gpos, roles, db.fps))
        if "stand" in db.clip_names[c].lower() and main == 0 or db.clip_names[c].lower().endswith("_stand"):
            still = standing_mask(hips, db.fps)
            if still.any():
                stand.append(db.toe_height[rows][still])
    return dict(knee_jerk_deg_s2={g: float(np.percentile(np.concatenate(v), 99)) for g, v in acc.items()},
                plant_drift_m=drift, hips_dip_m=dip, longest_repeat_s=repeat,
                standing_height_m=float(np.concatenate(stand).mean()) if stand else None)


REPLAY_GAP_S = 4.0     # two visits of the same source second this close count as "in a row"
REPLAY_MIN_S = 1.0 / 3.0   # a visit shorter than this (a few frames passing through) is no replay


def replays_in_a_row(db, rows, fps):
    """The most times one second of source motion (clip, whole second of it; a mirror is
    another clip) is played in a row: visits of at least REPLAY_MIN_S separated by less
    than REPLAY_GAP_S."""
    fps = int(round(fps))
    key = db.clip_index[rows].astype(np.int64) * 100000 + db.frame_index[rows] // fps
    change = np.flatnonzero(np.diff(key)) + 1
    starts = np.concatenate([[0], change])
    stops = np.concatenate([change, [len(key)]])
    last, chain, best = {}, {}, 0
    for a, b in zip(starts, stops):
        if b - a < REPLAY_MIN_S * fps:
            continue
        k = int(key[a])
        if k in last and a - last[k] < REPLAY_GAP_S * fps:
            chain[k] += 1
        else:
            chain[k] = 1
        last[k] = b
        best = max(best, chain[k])
    return best


def reach_limited_frames(heads, roles, knees, margin_m, tolerance_m=1e-4):
    """Frames (count) where a leg is stretched to within tolerance_m of its hard reach
    limit (thigh + shin - margin_m): the knee held at the IK's clamp."""
    count = 0
    for side, knee in zip(("left", "right"), knees):
        up, foot = heads[:, roles[f"{side}_thigh"]], heads[:, roles[f"{side}_foot"]]
        l1 = np.linalg.norm(heads[:, knee] - up, axis=-1)
        l2 = np.linalg.norm(foot - heads[:, knee], axis=-1)
        reach = np.linalg.norm(foot - up, axis=-1)
        count += int(np.count_nonzero(reach >= l1 + l2 - margin_m - tolerance_m))
    return count
