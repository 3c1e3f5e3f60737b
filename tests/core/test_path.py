"""core.path: arc-length path, jitter smoothing, drawn speed, monotone progress, errors."""

import numpy as np
import pytest

from core import path


def line_xy(length_m=4.0, step_m=0.02, direction=(1.0, 0.0)):
    s = np.arange(0.0, length_m + 1e-9, step_m)
    return s, s[:, None] * np.asarray(direction)[None, :]


def on_ground(xy):
    return np.c_[xy, np.zeros(len(xy))]


def figure8_xy(radius_m=1.5, n=801):
    """A lemniscate-like figure-8 crossing itself at the origin, drawn in one stroke."""
    a = np.linspace(0.0, 2.0 * np.pi, n)
    return np.c_[2.0 * radius_m * np.sin(a), radius_m * np.sin(2.0 * a)]


# --- geometry ----------------------------------------------------------------------

def test_uniform_resampling_and_length():
    _, xy = line_xy(3.0)
    p = path.path_from_points(on_ground(xy), spacing=0.05)
    assert p.length == pytest.approx(3.0, abs=1e-9)
    assert np.allclose(np.diff(p.arclength), 0.05)
    assert np.allclose(p.points[:, 1], 0.0)
    assert np.allclose(p.position_at([0.0, 1.234, 99.0]), [[0, 0], [1.234, 0], [3, 0]])
    assert np.allclose(p.tangent_at([0.0, 1.5, 3.0]), [[1, 0], [1, 0], [1, 0]])


def test_heights_are_ignored():
    _, xy = line_xy(3.0)
    flat = path.path_from_points(on_ground(xy))
    hilly = path.path_from_points(np.c_[xy, 0.2 * np.sin(xy[:, 0])])
    assert np.allclose(flat.points, hilly.points)


def test_jitter_smoothed_but_corner_kept():
    a = np.arange(0.0, 3.0 + 1e-9, 0.01)
    corner = np.r_[np.c_[a, 0 * a], np.c_[np.full(len(a) - 1, 3.0), a[1:]]]
    rng = np.random.default_rng(1)
    noisy = corner + rng.normal(0.0, 0.003, corner.shape)
    p = path.path_from_points(on_ground(noisy))
    cut_m = np.linalg.norm(p.points - [3.0, 0.0], axis=1).min()
    assert cut_m < 0.03                        # the 90-degree corner is rounded by < 3 cm
    # jitter is removed: the smoothed length is close to the true 6 m, the raw one is not
    raw_m = path.polyline_arclength(noisy)[-1]
    assert raw_m > 6.2
    assert p.length == pytest.approx(6.0, abs=0.05)
    # and the smoothed points stay close to the true L
    true_dist = np.minimum(np.abs(p.points[:, 1]) + (p.points[:, 0] > 3) * 9,
                           np.abs(p.points[:, 0] - 3.0) + (p.points[:, 1] < 0) * 9)
    assert np.percentile(true_dist, 95) < 0.005


def test_tiny_steps_do_not_create_zero_length_segments():
    _, xy = line_xy(2.0, step_m=0.001)       # 1 mm steps, as a slow mouse drag gives
    xy = np.repeat(xy, 3, axis=0)            # and repeated events
    p = path.path_from_points(on_ground(xy))
    assert p.length == pytest.approx(2.0, abs=1e-6)
    assert np.all(np.isfinite(p.tangents))


# --- speed -------------------------------------------------------------------------

def test_constant_speed():
    s, xy = line_xy(3.0)
    p = path.path_from_points(on_ground(xy), s / 1.0, speed_mode='CONSTANT', constant_speed=1.7)
    assert not p.timed
    assert np.allclose(p.speed, 1.7)


def test_drawn_speed_recovers_known_speed_within_5_percent():
    s, xy = line_xy(4.0, step_m=0.015)
    rng = np.random.default_rng(2)
    times = s / 1.2 + rng.uniform(-0.004, 0.004, len(s))   # mouse timestamps jitter by ms
    p = path.path_from_points(on_ground(xy), times, speed_mode='DRAWN')
    assert p.timed
    assert np.max(np.abs(p.speed / 1.2 - 1.0)) < 0.05
    assert np.median(p.speed) == pytest.approx(1.2, rel=0.01)


def test_drawn_speed_scale_and_limits():
    s, xy = line_xy(4.0)
    scaled = path.path_from_points(on_ground(xy), s / 1.0, drawn_speed_scale=2.5)
    assert np.allclose(scaled.speed, 2.5, rtol=0.01)
    fast = path.path_from_points(on_ground(xy), s / 20.0, speed_limits=(0.3, 3.8))
    slow = path.path_from_points(on_ground(xy), s / 0.05, speed_limits=(0.3, 3.8))
    assert np.allclose(fast.speed, 3.8) and np.allclose(slow.speed, 0.3)


def test_slow_then_fast_stroke_gives_slow_then_fast_profile():
    s, xy = line_xy(4.0)
    times = np.where(s < 2.0, s / 0.6, 2.0 / 0.6 + (s - 2.0) / 2.0)
    p = path.path_from_points(on_ground(xy), times)
    assert np.allclose(p.speed_at(np.linspace(0.0, 1.7, 20)), 0.6, rtol=0.02)
    assert np.allclose(p.speed_at(np.linspace(2.3, 4.0, 20)), 2.0, rtol=0.02)
    assert np.all(np.diff(p.speed) >= -1e-9)              # the change is a ramp, no dip
    assert p.time_at(4.0) == pytest.approx(times[-1], rel=0.02)


def test_a_pause_in_the_drawing_is_a_hold_where_the_clock_stands():
    """The pen stands still 2 s at 2 m of a 4 m stroke drawn at 1 m/s: a pause of 2 s
    there, the drawing speed elsewhere unchanged, and with the arrival the path stops at
    the pause and its clock stands there for the 2 s."""
    s, xy = line_xy(4.0)
    times = np.where(s < 2.0 - 1e-9, s, s + 2.0)           # the point at 2 m is held for 2 s
    still = np.repeat(xy[s == 2.0], 10, axis=0)              # the pen's points while it stands
    i = int(np.flatnonzero(s == 2.0)[0])
    xy = np.r_[xy[:i + 1], still, xy[i + 1:]]
    times = np.r_[times[:i + 1], s[i] + np.linspace(0.0, 2.0, 11)[1:], times[i + 1:]]
    p = path.path_from_points(on_ground(xy), times)
    assert len(p.pauses) == 1
    at_m, seconds = p.pauses[0]
    assert at_m == pytest.approx(2.0, abs=0.05) and seconds == pytest.approx(2.0, abs=0.05)
    assert np.allclose(p.speed, 1.0, rtol=0.03)               # no slow stretch around it
    arriving = path.with_arrival(p)
    assert arriving.pauses == p.pauses
    stand_s = arriving.time_at(at_m + 0.15) - arriving.time_at(at_m - 0.15)
    assert 2.0 <= stand_s <= 2.0 + 0.3 / path.STOP_SPEED_M_S
    assert arriving.speed_at(np.linspace(at_m - 0.1, at_m + 0.1, 41)).min() < 0.1    # it stops there
    assert arriving.time_at(4.0) > p.time_at(4.0) + 2.0


def test_a_slow_stroke_has_no_pauses():
    s, xy = line_xy(4.0)
    for pace_s_per_m in (1.0 / 0.05, 1.0, 1.0 / 3.0):
        assert path.path_from_points(on_ground(xy), s * pace_s_per_m).pauses == ()


def test_no_timing_falls_back_to_constant():
    _, xy = line_xy(3.0)
    for times in (None, np.zeros(len(xy)), np.full(len(xy), 7.0)):
        p = path.path_from_points(on_ground(xy), times, speed_mode='DRAWN', constant_speed=1.1)
        assert not p.timed and np.allclose(p.speed, 1.1)


def test_untimed_join_gets_the_drawing_pace_not_a_sprint():
    # two strokes joined by the caller with no time gap: the 1 m jump between them
    s1, a = line_xy(2.0)
    b = a + [3.0, 0.0]
    xy = np.r_[a, b]
    times = np.r_[s1 / 1.0, s1[-1] / 1.0 + s1 / 1.0]
    p = path.path_from_points(on_ground(xy), times)
    assert np.allclose(p.speed, 1.0, rtol=0.02)


def test_travel_time_integrates_pace():
    s, xy = line_xy(4.0)
    p = path.path_from_points(on_ground(xy), speed_mode='CONSTANT', constant_speed=2.0)
    assert p.time_at(4.0) == pytest.approx(2.0)
    assert p.arclength_after(1.0, 0.5) == pytest.approx(2.0)
    assert p.arclength_after(3.5, 10.0) == pytest.approx(4.0)    # stops at the end


# --- progress ----------------------------------------------------------------------

def test_nearest_forward_projects_between_samples():
    _, xy = line_xy(4.0)
    p = path.path_from_points(on_ground(xy))
    assert path.nearest_forward(p, [1.234, 0.3], 1.0) == pytest.approx(1.234, abs=1e-9)
    assert path.nearest_forward(p, [0.5, 0.3], 1.0) == pytest.approx(1.0)   # never back
    assert path.nearest_forward(p, [3.9, 0.0], 0.0, window_m=2.0) == pytest.approx(2.0)


def test_figure8_is_followed_in_drawn_order():
    p = path.path_from_points(on_ground(figure8_xy()))
    # a character walking the figure-8 slightly to one side, 1.4 m/s at 30 Hz
    s_true = np.arange(0.0, p.length, 1.4 / 30.0)
    normal = p.tangent_at(s_true) @ np.array([[0.0, 1.0], [-1.0, 0.0]])
    walker = p.position_at(s_true) + 0.15 * normal
    s_last, progress = 0.0, []
    for q in walker:
        s_last = path.nearest_forward(p, q, s_last)
        progress.append(s_last)
    progress = np.array(progress)
    assert np.all(np.diff(progress) >= 0.0)
    assert np.max(np.abs(progress - s_true)) < 0.05
    # the crossing is passed twice; a global nearest search would short-cut there
    crossings = np.flatnonzero(np.linalg.norm(p.position_at(s_true), axis=1) < 0.05)
    assert s_true[crossings].max() - s_true[crossings].min() > 0.4 * p.length
    s_global = np.array([p.arclength[np.argmin(np.linalg.norm(p.points - q, axis=1))]
                         for q in walker])
    assert np.max(np.abs(s_global - s_true)) > 1.0


# --- errors ------------------------------------------------------------------------

@pytest.mark.parametrize("points, message", [
    (np.zeros((0, 3)), "no points"),
    (np.array([[1.0, 2.0, 0.0]]), "single point"),
    (np.tile([[1.0, 2.0, 0.0]], (50, 1)), "same place"),
    (on_ground(line_xy(0.3)[1]), "at least 0.5 m"),
    (np.r_[on_ground(line_xy(2.0)[1]), [[np.nan, 0.0, 0.0]]], "NaN"),
    (np.r_[on_ground(line_xy(2.0)[1]), [[np.inf, 0.0, 0.0]]], "infinite"),
    (np.c_[np.zeros(100), np.zeros(100), np.linspace(0.0, 2.0, 100)], "vertical plane"),
    (np.c_[np.cos(np.linspace(0, 6.3, 200)), np.zeros(200), np.sin(np.linspace(0, 6.3, 200))],
     "vertical plane"),
    (np.zeros((5, 4)), "shape"),
])
def test_degenerate_inputs_raise_path_error(points, message):
    with pytest.raises(path.PathError, match=message):
        path.path_from_points(points)


def test_path_error_is_a_value_error_and_bad_times_raise():
    _, xy = line_xy(2.0)
    assert issubclass(path.PathError, ValueError)
    with pytest.raises(path.PathError, match="drawing times"):
        path.path_from_points(on_ground(xy), np.full(len(xy), np.nan))
    with pytest.raises(path.PathError, match="3 drawing times"):
        path.path_from_points(on_ground(xy), np.zeros(3))


def test_gentle_slope_is_not_a_vertical_stroke():
    x = np.linspace(0.0, 3.0, 100)
    p = path.path_from_points(np.c_[x, np.zeros(100), 0.8 * x])   # 39-degree ramp
    assert p.length == pytest.approx(3.0)


def test_piecewise_linear_matches_the_degree_1_spline():
    """Path.position_at / tangent_at run every frame: the same values as scipy's degree-1
    BSpline (which walks its knots linearly; the cost against path length is measured by
    benchmarks/bench_scale_path.py, not timed here)."""
    from scipy.interpolate import make_interp_spline
    rng = np.random.default_rng(3)
    x = np.r_[0.0, np.cumsum(rng.uniform(0.01, 0.1, 4999))]
    v = rng.normal(size=(5000, 2))
    f, g = path.PiecewiseLinear(x, v), make_interp_spline(x, v, k=1)
    q = np.r_[rng.uniform(-1.0, x[-1] + 1.0, 2000), x]
    np.testing.assert_allclose(f(q), g(q), atol=1e-12)
    np.testing.assert_allclose(np.array([f(s) for s in q[::97]]), g(q[::97]), atol=1e-12)
    assert f(q.reshape(-1, 2)).shape == (len(q) // 2, 2, 2) and f(1.0).shape == (2,)
