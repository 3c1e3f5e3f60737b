"""core.trajectory: the paper's cosine re-connection, DIRECT, facing, arrival, root frame."""

import numpy as np
import pytest

from core import features, path, trajectory


def straight_path(length_m=12.0, speed=1.4):
    x = np.linspace(0.0, length_m, int(length_m / 0.02) + 1)
    return path.path_from_points(np.c_[x, np.zeros_like(x), np.zeros_like(x)],
                                 speed_mode='CONSTANT', constant_speed=speed)


def circle_path(radius_m=3.0):
    a = np.linspace(0.0, 1.5 * np.pi, 600)
    return path.path_from_points(np.c_[radius_m * np.cos(a), radius_m * np.sin(a), 0 * a],
                                 speed_mode='CONSTANT', constant_speed=1.4)


def distance_to_path(p, points):
    """Distance (K,) from points (K, 2) to the resampled polyline (dense enough: 5 cm)."""
    fine = p.position_at(np.linspace(0.0, p.length, int(p.length / 0.002) + 1))
    return np.min(np.linalg.norm(points[:, None, :] - fine[None, :, :], axis=-1), axis=1)


def max_turn_rate_deg_s(future, dt):
    heading = np.unwrap(np.arctan2(future.directions[:, 1], future.directions[:, 0]))
    return np.degrees(np.max(np.abs(np.diff(heading)))) / dt


def test_feature_times():
    assert trajectory.FUTURE_TIMES_S == pytest.approx((1 / 3, 2 / 3, 1.0))


def test_on_path_future_is_the_path_ahead_at_path_speed():
    p = straight_path(speed=1.5)
    f = trajectory.future_trajectory(p, 2.0, [2.0, 0.0])
    assert np.allclose(f.positions, [[2.5, 0], [3.0, 0], [3.5, 0]])
    assert np.allclose(f.directions, [[1, 0]] * 3)
    assert np.allclose(f.path_s, [2.5, 3.0, 3.5])
    assert not f.arrived


def test_blend_starts_at_character_and_is_on_path_by_range():
    p = circle_path()
    character = np.array([3.0, 0.0]) + [0.8, -0.3]         # off the path, outside the circle
    s_now = path.nearest_forward(p, character, 0.0)
    for range_s in (0.5, 1.0, 1.5):
        f = trajectory.dense_future(p, s_now, character, horizon_s=2.0, dt=1 / 30,
                                    blend_range_s=range_s)
        assert np.allclose(f.positions[0], character, atol=1e-12)       # t_0 = the character
        after = f.times_s >= range_s - 1e-9
        assert np.max(distance_to_path(p, f.positions[after])) < 0.01   # on the path by RANGE
        before = (f.times_s > 0) & (f.times_s < 0.8 * range_s)
        assert np.min(distance_to_path(p, f.positions[before])) > 0.01  # and not before


def test_blend_vs_direct_fig3_bounded_turn_rate_vs_corner():
    """Character 2 m to the side of a straight path (the paper's Fig. 3)."""
    p = straight_path(speed=1.4)
    character = np.array([0.0, 2.0])
    s_now = path.nearest_forward(p, character, 0.0)
    rates = {}
    for mode in ('BLEND', 'DIRECT'):
        for dt in (1 / 30, 1 / 240):
            f = trajectory.dense_future(p, s_now, character, horizon_s=2.5, dt=dt, mode=mode)
            assert np.allclose(f.positions[0], character)
            assert np.max(distance_to_path(p, f.positions[f.times_s >= 1.5])) < 0.01
            rates[mode, dt] = max_turn_rate_deg_s(f, dt)
    # BLEND: a smooth curve, the rate converges as dt shrinks and stays under the analytic
    # maximum pi^2 * offset / (2 RANGE^2 * speed) = 404 deg/s at tau = 0
    bound = np.degrees(np.pi ** 2 * 2.0 / (2.0 * 1.0 * 1.4))
    assert rates['BLEND', 1 / 240] <= bound * 1.01
    assert rates['BLEND', 1 / 240] == pytest.approx(rates['BLEND', 1 / 30], rel=0.05)
    # DIRECT: a 90-degree corner where it meets the path: the rate grows as 90 deg / dt
    assert rates['DIRECT', 1 / 30] == pytest.approx(90.0 * 30, rel=0.01)
    assert rates['DIRECT', 1 / 240] == pytest.approx(90.0 * 240, rel=0.01)
    assert rates['DIRECT', 1 / 240] > 20 * rates['BLEND', 1 / 240]


def test_blend_facing_turns_toward_the_path_then_follows_it():
    p = straight_path()
    f = trajectory.dense_future(p, 0.0, [0.0, 2.0], horizon_s=2.0, dt=1 / 30)
    assert np.allclose(f.directions[0], [1.0, 0.0])              # starts along the path
    mid = np.argmin(np.abs(f.times_s - 0.5))
    assert f.directions[mid, 1] < -0.5                           # heads toward the path
    assert np.allclose(f.directions[f.times_s >= 1.0], [1.0, 0.0], atol=1e-9)
    assert np.allclose(np.linalg.norm(f.directions, axis=1), 1.0)


def test_direct_heads_straight_for_the_nearest_point():
    p = straight_path(speed=1.0)
    f = trajectory.dense_future(p, 3.0, [3.0, 1.0], horizon_s=2.0, dt=0.25, mode='DIRECT')
    assert np.allclose(f.positions[f.times_s <= 1.0, 0], 3.0)    # straight down to (3, 0)
    assert np.allclose(f.directions[(f.times_s > 0) & (f.times_s < 1.0)], [0, -1])
    assert np.allclose(f.positions[-1], [4.0, 0.0])              # then along at 1 m/s


def test_future_follows_the_speed_profile():
    x = np.arange(0.0, 6.0 + 1e-9, 0.02)
    times = np.where(x < 3.0, x / 0.6, 3.0 / 0.6 + (x - 3.0) / 2.0)
    p = path.path_from_points(np.c_[x, 0 * x, 0 * x], times)
    slow = trajectory.future_trajectory(p, 0.5, [0.5, 0.0])
    fast = trajectory.future_trajectory(p, 4.0, [4.0, 0.0])
    assert np.allclose(slow.path_s - 0.5, 0.6 * np.array(trajectory.FUTURE_TIMES_S), rtol=0.02)
    assert np.allclose(fast.path_s - 4.0, 2.0 * np.array(trajectory.FUTURE_TIMES_S), rtol=0.02)


def test_arrival_clamps_at_the_end_and_keeps_the_last_facing():
    p = straight_path(length_m=3.0, speed=1.4)
    f = trajectory.future_trajectory(p, 2.5, [2.5, 0.2])
    assert f.arrived
    assert np.allclose(f.positions[-1], [3.0, 0.0])
    assert f.path_s[-1] == pytest.approx(3.0)
    assert np.allclose(f.positions[1:], [[3.0, 0.2 * 0.25], [3.0, 0.0]])
    # facing after arrival: the last facing while moving, not a sidestep toward the path
    assert np.allclose(f.directions[1], f.directions[0])
    assert f.directions[-1] @ [1.0, 0.0] > 0.9
    early = trajectory.future_trajectory(p, 0.0, [0.0, 0.0])
    assert not early.arrived


def test_already_at_the_end_faces_the_last_tangent():
    p = straight_path(length_m=3.0)
    for mode in ('BLEND', 'DIRECT'):
        f = trajectory.future_trajectory(p, 3.0, [3.0, 0.0], mode=mode)
        assert f.arrived and np.allclose(f.positions, [[3, 0]] * 3)
        assert np.allclose(f.directions, [[1, 0]] * 3)


def test_root_local_convention():
    heading = np.pi / 2                                    # facing +Y: left is -X
    assert np.allclose(features.to_local(np.array([[0, 1], [-1, 0], [1, 0]]), heading),
                       [[1, 0], [0, 1], [0, -1]])
    assert np.allclose(features.to_local(np.array([[5, 3]]) - [5, 1], heading), [[2, 0]])
    p = straight_path()
    f = trajectory.future_trajectory(p, 1.0, [1.0, 0.0])
    pos = features.to_local(f.positions - [1.0, 0.0], np.pi)   # walking backwards
    dirs = features.to_local(f.directions, np.pi)
    assert np.allclose(pos, -1.4 * np.array(trajectory.FUTURE_TIMES_S)[:, None] * [1, 0])
    assert np.allclose(dirs, [[-1, 0]] * 3)


def test_unknown_mode_raises():
    with pytest.raises(ValueError, match="BLEND"):
        trajectory.future_trajectory(straight_path(), 0.0, [0, 0], mode='SPLINE')


def test_a_character_a_little_past_a_hold_faces_along_the_path_not_back_at_its_mark():
    """A 2 s hold at 3 m (core.marks.scheduled_path: the path's clock stands still there):
    a character 0.2 m past the mark, while the clock is at it, is pulled back by the blend
    and still faces the way the path goes (not back at its mark)."""
    from core import marks
    held = marks.scheduled_path(straight_path(6.0), (marks.Mark(number=1, distance_m=3.0, hold_s=2.0),), 1,
                                30.0, (0.3, 3.0))
    future = trajectory.future_trajectory(held, 3.0, [3.2, 0.0], on_clock=True)
    assert np.all(future.path_s < 3.05) and np.all(future.positions[:, 0] < 3.2)   # held, pulled back
    assert np.all(future.directions[:, 0] > 0.99), future.directions               # facing +x, along the path
