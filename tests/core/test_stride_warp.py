"""The stride warp's math (core.stride_warp): the scale's target, its spring, the library's
stops; the matcher's use of it is in test_matching.py."""

import numpy as np
import pytest

from core import stride_warp

DT_S = 1.0 / 30.0


@pytest.mark.parametrize("desired, root, expected", [
    (1.4, 1.4, 1.0),            # the clip keeps the asked speed
    (1.4, 1.3, 1.0),            # within the dead band: played as captured
    (1.4, 1.0, 1.26 / 1.0),     # too slow: up to the band's edge, 0.9 x 1.4 m/s
    (1.4, 0.8, 1.3),            # far too slow: the longest stride
    (1.2, 1.5, 1.32 / 1.5),     # too fast: down to 1.1 x 1.2 m/s
    (0.2, 1.2, 0.8),            # far too fast: the shortest stride
    (1.4, 0.1, 1.0),            # turning on the spot: unwarped
])
def test_the_scale_brings_the_root_speed_to_the_band_around_the_desired_speed(desired, root, expected):
    assert stride_warp.scale_target(desired, root) == pytest.approx(expected)


def test_stopping_lets_the_stride_shrink_to_rest():
    assert stride_warp.scale_target(0.0, 1.2, lowest=stride_warp.STOP_STRIDE_SCALE) == 0.0
    warp = stride_warp.StrideWarp(DT_S)
    scales = [warp.step(0.0, 1.2, stopping=True) for _ in range(60)]
    assert scales[-1] < 0.02 and min(scales) >= 0.0


def test_the_scale_follows_a_jumping_target_with_a_continuous_rate():
    """A target that jumps from 1 to 1.3 moves the scale without a step in its rate: the
    root's acceleration (scale rate x speed) has no step, its jerk stays bounded."""
    warp = stride_warp.StrideWarp(DT_S)
    scales = np.array([warp.step(1.4, 1.4 if k < 10 else 0.9) for k in range(90)])
    assert scales[:10] == pytest.approx(1.0)
    rate = np.diff(scales) / DT_S
    assert abs(rate[10]) < 0.5                          # the first step after the jump is small
    assert np.max(np.abs(np.diff(rate))) / DT_S < 60.0  # (1/s^2) bounded change of rate
    assert scales.max() <= 1.3 + 1e-9                   # critically damped: no overshoot
    target = 1.26 / 0.9
    halflife_frames = int(round(stride_warp.SCALE_HALFLIFE_S / DT_S))
    assert abs(scales[10 + 4 * halflife_frames] - min(target, 1.3)) < 0.05 * 0.3


def test_follow_target_is_the_critically_damped_spring_toward_the_target():
    scale, rate = stride_warp.follow_target(1.0, 0.0, 1.0, 0.25, DT_S)
    assert (scale, rate) == (1.0, 0.0)                 # at the target at rest: stays
    scale, rate = stride_warp.follow_target(1.0, 0.0, 2.0, 0.25, 10.0)
    assert scale == pytest.approx(2.0, abs=1e-6) and rate == pytest.approx(0.0, abs=1e-6)


class _Db:
    def __init__(self, labels, clip_starts, fps=30.0):
        self.gait, self.clip_starts, self.fps = np.array(labels, np.int8), np.array(clip_starts), fps


def test_a_library_has_stops_when_a_clip_stands_after_walking():
    from core import gait
    walk, stand = gait.WALK, gait.STAND
    starting = _Db([stand] * 30 + [walk] * 60, [0, 90])       # stands, then walks: a start
    stopping = _Db([walk] * 60 + [stand] * 30, [0, 90])       # walks, then stands: a stop
    two = _Db([walk] * 60 + [stand] * 30, [0, 60, 90])        # the stand is another clip's
    assert not stride_warp.has_stops(starting)
    assert stride_warp.has_stops(stopping)
    assert not stride_warp.has_stops(two)


def test_a_warped_bake_locks_its_feet_without_moving_the_body_toward_them():
    """The warp stretches strides on purpose: the lock's body move toward out-of-reach
    planted feet (FootLockSettings.hips_shift_max_m) would undo it and pop."""
    from core import footlock
    assert stride_warp.foot_lock_settings(None) is None                  # not simulated by a Matcher
    assert stride_warp.foot_lock_settings(np.ones(90)) is None           # unwarped: the default lock
    settings = stride_warp.foot_lock_settings(np.r_[np.ones(30), np.linspace(1.0, 1.3, 60)])
    assert settings.hips_shift_max_m == 0.0
    assert settings.soft_reach_m == footlock.FootLockSettings().soft_reach_m   # the rest as default
