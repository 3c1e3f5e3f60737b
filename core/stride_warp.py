"""Stride warping: the root keeps the drawn speed where the matched clips cannot.

A thin capture library (a few turning walks, no clip that stops) is matched at the speeds
its clips have: slower than the path asks on tight curves, walking on past the path's end.
Game engines meet the asked speed with a warp of the root motion playing (Unreal's Stride
Warping, StrideScale = LocomotionSpeed / RootMotionSpeed, with its play-rate adjustment):
here the matcher scales the root's travel and turn of the frame playing by a stride scale,
and foot locking (core.footlock) keeps the planted feet where they stand, so the legs take
longer or shorter strides.

The scale's target is the desired speed over the root speed of the frame playing, only for
the part of the mismatch beyond a dead band (a library that keeps the drawn speed within it
plays as captured: the bundled ACCAD clips), clamped to a range strides can stretch or
shrink to, and 1 where the root hardly moves (turns on the spot, stands: Unreal's minimum
root motion speed). Approaching the path's end, a library without stopping motion may
shrink the stride to rest, so the character stops at the end rather than walk past it.
The scale follows its target through a critically damped spring (core.spring): it changes
with a continuous rate, so the root's acceleration has no step and the joints no pop.
"""

import numpy as np

from . import gait
from .footlock import FootLockSettings
from .spring import decay_spring_damper_exact

# --- tunables ------------------------------------------------------------------------------
MIN_STRIDE_SCALE = 0.8          # strides shrink to this share of the clip's at the most
MAX_STRIDE_SCALE = 1.3          # and stretch to this (the legs' reach, foot locked)
STOP_STRIDE_SCALE = 0.0         # at the end, without stopping clips: down to rest
SPEED_DEAD_BAND = 0.1           # root speed within this share of the desired speed: unwarped
MIN_ROOT_SPEED_M_S = 0.3        # slower root motion (turns on the spot, stands) is not warped
SCALE_HALFLIFE_S = 0.25         # the scale's spring toward its target
STOP_AFTER_MOVING_S = 0.5       # a stop: standing frames after this much walking in one clip


def scale_target(desired_speed_m_s, root_speed_m_s, lowest=MIN_STRIDE_SCALE, highest=MAX_STRIDE_SCALE,
                 dead_band=SPEED_DEAD_BAND, min_root_speed_m_s=MIN_ROOT_SPEED_M_S):
    """The stride scale (scalar, 1 unwarped) that brings the root speed (m/s) of the frame
    playing to within dead_band of the desired speed (m/s), clamped to [lowest, highest];
    1 where the root moves slower than min_root_speed_m_s."""
    if root_speed_m_s < min_root_speed_m_s:
        return 1.0
    wanted_m_s = np.clip(root_speed_m_s, (1.0 - dead_band) * desired_speed_m_s, (1.0 + dead_band) * desired_speed_m_s)
    return float(np.clip(wanted_m_s / root_speed_m_s, lowest, highest))


def follow_target(scale, scale_rate_per_s, target, halflife_s, dt_s):
    """(scale, its rate 1/s) after dt_s seconds of a critically damped spring toward
    `target`: the offset from the target decays, so a target that jumps moves the scale
    with a continuous rate."""
    offset, scale_rate_per_s = decay_spring_damper_exact(scale - target, scale_rate_per_s, halflife_s, dt_s)
    return max(0.0, float(target + offset)), float(scale_rate_per_s)


def has_stops(db, after_moving_s=STOP_AFTER_MOVING_S):
    """True when the database holds stopping motion: a clip with standing frames (db.gait)
    after at least after_moving_s of walking or running."""
    labels = np.asarray(db.gait)
    moving_frames = max(1, int(round(after_moving_s * db.fps)))
    for c in range(len(db.clip_starts) - 1):
        clip = labels[db.clip_starts[c]:db.clip_starts[c + 1]]
        moved = np.cumsum(clip != gait.STAND)
        if np.any((clip == gait.STAND) & (moved >= moving_frames)):
            return True
    return False


def foot_lock_settings(stride_scale):
    """The foot lock (core.footlock.FootLockSettings) for a bake whose root motion had the
    stride scales (T,) (Simulation.stride_scale), or None for the default lock. A warped
    bake's strides are longer or shorter than its clips' on purpose: its planted feet are
    out of the animation's reach by design, and the lock's move of the body toward them
    (hips_shift_max_m) would undo the warp and pop at every clip switch (Bandai Namco
    alone, foot locking on, figure-8 / zigzag / radius-2.5 circle: 246 / 185 / 163 m/s^2
    with the move, 131 / 120 / 116 without); the legs stretch (soft reach) instead."""
    if stride_scale is None or np.all(np.asarray(stride_scale) == 1.0):
        return None
    return FootLockSettings(hips_shift_max_m=0.0)


class StrideWarp:
    """The stride scale of a bake, stepped once per frame.

    step(desired_speed_m_s, root_speed_m_s, stopping) returns the scale for this frame's
    root motion; stopping: the path's end is ahead and the library has no stop to play (the
    stride may shrink to STOP_STRIDE_SCALE)."""

    def __init__(self, dt_s, halflife_s=None):
        self.dt_s = dt_s
        self.halflife_s = SCALE_HALFLIFE_S if halflife_s is None else halflife_s
        self.scale, self.rate_per_s = 1.0, 0.0

    def step(self, desired_speed_m_s, root_speed_m_s, stopping=False):
        lowest = STOP_STRIDE_SCALE if stopping else MIN_STRIDE_SCALE
        target = scale_target(desired_speed_m_s, root_speed_m_s, lowest, MAX_STRIDE_SCALE, SPEED_DEAD_BAND,
                              MIN_ROOT_SPEED_M_S)
        self.scale, self.rate_per_s = follow_target(self.scale, self.rate_per_s, target, self.halflife_s, self.dt_s)
        return self.scale
