"""The 27-number motion-matching feature of a frame (PAPER.md) and the root frame.

Root frame: the hips projected on the ground, facing perpendicular to the line between
the upper legs. Heading angle theta (radians, counter-clockwise from +X): forward is
(cos theta, sin theta), left is (-sin theta, cos theta); root-local 2D coordinates of a
ground vector v are (v . forward, v . left). Z is up; the ground is z = 0.
"""

import numpy as np

from .defaults import FEATURE_WEIGHTS

FUTURE_TIMES_S = (1.0 / 3.0, 2.0 / 3.0, 1.0)
FEATURE_SIZE = 27
# Slices of the feature vector.
LEFT_FOOT_POSITION = slice(0, 3)
LEFT_FOOT_VELOCITY = slice(3, 6)
RIGHT_FOOT_POSITION = slice(6, 9)
RIGHT_FOOT_VELOCITY = slice(9, 12)
HIP_VELOCITY = slice(12, 15)
TRAJECTORY_POSITIONS = slice(15, 21)
TRAJECTORY_DIRECTIONS = slice(21, 27)
POSE = slice(0, 15)
TRAJECTORY = slice(15, 27)
# Normalisation groups: each group is scaled by one number (mean standard deviation).
GROUPS = {
    "foot_position": np.r_[0:3, 6:9],
    "foot_velocity": np.r_[3:6, 9:12],
    "hip_velocity": np.r_[12:15],
    "trajectory_position": np.r_[15:21],
    "trajectory_direction": np.r_[21:27],
}
# Defaults after Holden's Motion-Matching.
# The least standard deviation a group is normalised by (its units: metres, m/s, or the
# cosine and sine of a turn). A library of nearly straight walks (Bandai Namco's) has
# future turns that vary little (std 0.06 against ACCAD's 0.27); normalised by that, the
# wobble of a walk's heading outweighed its pace and the path's speed was lost. Drawn
# paths turn more than that (a 4 m circle at 1.4 m/s: sin 0.35 after a second).
MIN_GROUP_STD = {"trajectory_direction": 0.2}


def future_frames(fps):
    """Frame offsets of the future samples at `fps` (10, 20, 30 at 30 Hz)."""
    return tuple(int(round(t * fps)) for t in FUTURE_TIMES_S)


def root_frame(hips, left_thigh, right_thigh):
    """Root ground positions (F, 2) and headings (F,) from world joint positions (F, 3)."""
    across = right_thigh[:, :2] - left_thigh[:, :2]
    # forward = up x across
    heading = np.arctan2(across[:, 0], -across[:, 1])
    return hips[:, :2].copy(), heading


def to_local(v, heading):
    """Ground vectors (..., 2) into the root-local frame of `heading` (...,) radians."""
    c, s = np.cos(heading), np.sin(heading)
    return np.stack([v[..., 0] * c + v[..., 1] * s, -v[..., 0] * s + v[..., 1] * c], axis=-1)


def to_world(v, heading):
    """Root-local ground vectors (..., 2) back to world (inverse of to_local)."""
    c, s = np.cos(heading), np.sin(heading)
    return np.stack([v[..., 0] * c - v[..., 1] * s, v[..., 0] * s + v[..., 1] * c], axis=-1)


def to_local3(v, heading):
    """3D vectors (..., 3): ground part into the root-local frame, height unchanged."""
    return np.concatenate([to_local(v[..., :2], heading), v[..., 2:3]], axis=-1)


def velocity(positions, fps):
    """Velocities (F, ...) in units per second by central differences (one-sided at the ends)."""
    if len(positions) < 2:
        return np.zeros_like(positions)
    return np.gradient(positions, axis=0) * fps


def wrap_angle(a):
    """Angles (...) radians wrapped into [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def clip_features(hips, left_thigh, right_thigh, left_foot, right_foot, fps):
    """Features (F, 27) of one clip from world joint positions (F, 3) at `fps`.

    Future samples past the clip's end repeat its last frame; such frames must not be
    candidates (see `candidate_mask`).
    """
    frames = len(hips)
    root_xy, heading = root_frame(hips, left_thigh, right_thigh)
    origin = np.concatenate([root_xy, np.zeros((frames, 1))], axis=1)
    out = np.empty((frames, FEATURE_SIZE))
    out[:, LEFT_FOOT_POSITION] = to_local3(left_foot - origin, heading)
    out[:, RIGHT_FOOT_POSITION] = to_local3(right_foot - origin, heading)
    out[:, LEFT_FOOT_VELOCITY] = to_local3(velocity(left_foot, fps), heading)
    out[:, RIGHT_FOOT_VELOCITY] = to_local3(velocity(right_foot, fps), heading)
    out[:, HIP_VELOCITY] = to_local3(velocity(hips, fps), heading)
    index = np.arange(frames)
    for k, offset in enumerate(future_frames(fps)):
        future = np.minimum(index + offset, frames - 1)
        out[:, 15 + 2 * k:17 + 2 * k] = to_local(root_xy[future] - root_xy, heading)
        turn = heading[future] - heading
        out[:, 21 + 2 * k:23 + 2 * k] = np.stack([np.cos(turn), np.sin(turn)], axis=-1)
    return out


def candidate_mask(frames, fps):
    """(F,) True for frames whose whole future window lies inside the clip."""
    return np.arange(frames) + max(future_frames(fps)) < frames


def normalisation(features, mask, weights=None):
    """Per-group (mean (27,), scale (27,)): normalised = (x - mean) / scale.

    scale is the group's mean standard deviation over candidate frames (at least
    MIN_GROUP_STD) divided by its weight, so a weight of 0 removes the group from the
    distance (scale = inf).
    """
    weights = {**FEATURE_WEIGHTS, **(weights or {})}
    rows = features[mask] if np.any(mask) else features
    mean = rows.mean(axis=0)
    std = rows.std(axis=0)
    scale = np.empty(FEATURE_SIZE)
    for name, idx in GROUPS.items():
        group_std = max(float(np.mean(std[idx])), MIN_GROUP_STD.get(name, 1e-6))
        w = float(weights[name])
        scale[idx] = group_std / w if w > 0 else np.inf
    return mean, scale
