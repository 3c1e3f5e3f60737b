"""The ground's height field (core/ground.py) and the body on it (core/ground_contact.py)."""

import numpy as np
import pytest

from core import ground, ground_contact, ground_steps, quat


def field_of(height, spec=None, fallback_z=0.0, hole=None):
    """A HeightField of height(xy) -> z sampled on spec (default: 10 m x 4 m at 5 cm), its
    normals from the height's gradient; hole(xy) -> bool cells with no face."""
    spec = spec or ground.footprint_grid(np.array([[0.0, 0.0], [10.0, 4.0]]), margin_m=0.5)
    xy = spec.points_xy()
    z = height(xy)
    e = 1e-4
    gx = (height(xy + [e, 0.0]) - height(xy - [e, 0.0])) / (2 * e)
    gy = (height(xy + [0.0, e]) - height(xy - [0.0, e])) / (2 * e)
    n = np.stack([-gx, -gy, np.ones_like(gx)], axis=1)
    if hole is not None:
        z = np.where(hole(xy), np.nan, z)
    return ground.HeightField(spec, z, n, fallback_z)


def ramp(deg):
    return lambda xy: np.tan(np.radians(deg)) * xy[:, 0]


def test_footprint_grid_covers_the_points_with_margin_and_caps_the_cells():
    spec = ground.footprint_grid(np.array([[0.0, 0.0], [4.0, 2.0]]), margin_m=1.0, cell_m=0.05)
    pts = spec.points_xy()
    assert pts.min(axis=0) == pytest.approx([-1.0, -1.0])
    assert np.all(pts.max(axis=0) >= [5.0 - 1e-9, 3.0 - 1e-9])
    assert spec.cell_m == 0.05
    big = ground.footprint_grid(np.array([[0.0, 0.0], [1000.0, 1000.0]]), max_cells=10_000)
    assert np.prod(big.shape) <= 10_500 and big.cell_m > 5.0


def test_bilinear_lookup_is_exact_on_a_plane_and_between_cells():
    f = field_of(ramp(10.0))
    xy = np.random.default_rng(0).uniform([0, 0], [10, 4], size=(500, 2))
    assert np.max(np.abs(f.heights_at(xy) - np.tan(np.radians(10.0)) * xy[:, 0])) < 1e-9
    n = f.normals_at(xy)
    assert np.degrees(np.arccos(n[:, 2])) == pytest.approx(np.full(500, 10.0), abs=1e-6)
    assert f.heights_at(np.zeros((3, 4, 2))).shape == (3, 4)


def test_outside_the_grid_and_over_holes_the_ground_is_flat_at_the_fallback():
    f = field_of(ramp(10.0), fallback_z=0.25, hole=lambda xy: (xy[:, 0] > 4.0) & (xy[:, 0] < 6.0))
    assert f.heights_at(np.array([[5.0, 1.0], [50.0, 1.0]])) == pytest.approx([0.25, 0.25])
    assert f.normals_at(np.array([[5.0, 1.0]]))[0] == pytest.approx([0, 0, 1])
    assert f.missing_at(np.array([[5.0, 1.0], [2.0, 1.0], [50.0, 1.0]])).tolist() == [True, False, True]
    path = np.stack([np.linspace(0, 10, 101), np.full(101, 1.0)], axis=1)
    (a, b), = ground.missing_stretches(f, path, path[:, 0])
    assert a == pytest.approx(4.1, abs=0.11) and b == pytest.approx(5.9, abs=0.11)


def test_a_face_seen_from_below_gets_an_upward_normal():
    spec = ground.footprint_grid(np.zeros((1, 2)), margin_m=0.2)
    f = ground.HeightField(spec, np.zeros(spec.shape), np.tile([0.0, 0.0, -1.0], spec.shape + (1,)))
    assert f.normals_at(np.zeros((1, 2)))[0] == pytest.approx([0, 0, 1])


def kerb(height_m=0.15, at_x=5.0):
    return lambda xy: np.where(xy[:, 0] > at_x, height_m, 0.0)


def test_plant_floors_hold_each_plant_and_ease_between_them():
    f = field_of(kerb())
    x = np.linspace(3.0, 7.0, 81)
    tip = np.stack([x, np.full_like(x, 1.0)], axis=1)
    contact = np.zeros(81, bool)
    contact[:20] = contact[60:] = True
    floor = ground_contact.plant_floors(f, tip, contact)
    assert np.all(floor[:20] == 0.0) and np.all(floor[60:] == pytest.approx(0.15))
    assert np.all(np.diff(floor[20:60]) >= -1e-12)          # rises monotonically in between


def test_a_swinging_toe_never_goes_below_the_ground_under_it():
    f = field_of(kerb())
    x = np.linspace(3.0, 7.0, 41)           # crosses the kerb early in the swing
    x[10:] = 5.2 + (x[10:] - x[10]) * 0.05
    tip = np.stack([x, np.full_like(x, 1.0)], axis=1)
    contact = np.zeros(41, bool)
    contact[:5] = True
    contact[-5:] = True
    floor = ground_contact.foot_floor(f, tip, contact, fps=30.0)
    assert np.all(floor >= f.heights_at(tip) - 1e-9)


def test_hips_offset_is_smooth_over_a_kerb_and_lower_on_a_slope():
    fps = 30.0
    f = field_of(kerb())
    x = np.linspace(2.0, 8.0, 181)
    hips = np.stack([x, np.full_like(x, 1.0)], axis=1)
    floors = np.stack([f.heights_at(hips)] * 2, axis=1)
    dz = ground_contact.hips_ground_offset(f, hips, floors, 0.0, fps)
    assert dz[0] == pytest.approx(0.0, abs=1e-6) and dz[-1] == pytest.approx(0.15, abs=1e-6)
    accel = np.diff(dz, 2) * fps ** 2
    # a step of h low-passed by a Gaussian of sigma s peaks at h / (s^2 sqrt(2 pi e))
    sigma = ground_contact.HIPS_GROUND_SMOOTHING_S
    assert np.max(np.abs(accel)) < 1.2 * 0.15 / (sigma ** 2 * np.sqrt(2 * np.pi * np.e))
    slope = field_of(ramp(10.0))
    under = slope.heights_at(hips)
    lower = np.stack([under - 0.06, under + 0.06], axis=1)        # the back foot's plant 6 cm lower
    dz = ground_contact.hips_ground_offset(slope, hips, lower, 0.0, fps)
    assert dz[60:120] == pytest.approx(under[60:120] - 0.06, abs=1e-3)


def test_foot_tilt_turns_up_onto_the_normal_while_planted_and_is_clamped():
    contact = np.zeros(60, bool)
    contact[10:50] = True
    tip = np.tile([5.0, 1.0], (60, 1))
    for deg, expected in ((10.0, 10.0), (35.0, ground_contact.FOOT_TILT_MAX_DEG)):
        tilt = ground_contact.foot_tilt(field_of(ramp(deg)), tip, contact)
        up = quat.mul_vec(tilt, np.tile([0.0, 0.0, 1.0], (60, 1)))
        angle = np.degrees(np.arccos(np.clip(up[:, 2], -1, 1)))
        assert angle[20:40] == pytest.approx(np.full(20, expected), abs=1e-6)
        assert angle[0] < 0.1 and angle[-1] < 0.1
        assert up[30, 0] < 0.0          # toward the slope's normal (uphill along +x: tips back)
    flat = ground_contact.foot_tilt(field_of(lambda xy: np.zeros(len(xy))), tip, contact)
    assert flat == pytest.approx(np.tile([1.0, 0, 0, 0], (60, 1)))


def test_a_scaled_ground_is_the_same_ground_at_the_capture_size():
    f = field_of(ramp(10.0))
    g = ground.scaled_about(f, [2.0, 1.0], 2.0)
    xy = np.array([[2.5, 1.0], [3.0, 1.5]])
    world = np.array([2.0, 1.0]) + (xy - [2.0, 1.0]) * 2.0
    assert g.heights_at(xy) == pytest.approx(f.heights_at(world) / 2.0)
    assert ground.scaled_about(f, [2.0, 1.0], 1.0) is f


def test_only_the_cells_near_the_path_are_sampled():
    path = np.array([[0.0, 0.0], [10.0, 10.0]])           # two points: the cells along the whole segment
    spec = ground.footprint_grid(path, margin_m=1.0)
    near = ground.near_cells(spec, path, margin_m=1.0)
    pts = spec.points_xy()
    across = np.abs(pts[:, 0] - pts[:, 1]) / np.sqrt(2.0)   # distance from the diagonal
    inside = (pts.min(axis=1) >= 0.0) & (pts.max(axis=1) <= 10.0)
    assert near[inside & (across < 0.9)].all() and not near[across > 1.2].any()
    assert near.mean() < 0.35
    dense = ground.dense_polyline(path, 0.05)
    assert np.max(np.linalg.norm(np.diff(dense, axis=0), axis=1)) <= 0.05 + 1e-9
    assert dense[0] == pytest.approx(path[0]) and dense[-1] == pytest.approx(path[-1])


def test_a_foot_at_a_kerb_edge_stands_on_the_edge_and_one_on_a_slope_on_the_slope():
    tip = np.array([[4.95, 1.0]])                 # the toe tip just before the kerb
    heel_on_kerb = np.array([[5.1, 1.0]])         # walking back toward a kerb: the heel is over its top
    assert ground_contact.under_foot(field_of(kerb()), tip, (heel_on_kerb,))[0] == pytest.approx(0.15)
    assert ground_contact.under_foot(field_of(kerb()), heel_on_kerb, (tip,))[0] == pytest.approx(0.15)
    slope = field_of(ramp(10.0))
    uphill_heel = np.array([[5.2, 1.0]])          # on a plane the sole's points lie on the tip's plane
    assert ground_contact.under_foot(slope, tip, (uphill_heel,))[0] == pytest.approx(slope.heights_at(tip)[0])


# --- steps too high to walk (core/ground_steps.py) ---------------------------------------

def profile(height, length_m=10.0, spacing_m=0.05):
    """(arc length (N,), heights (N,), points (N, 2)) of a straight path along +x at y = 1."""
    s = np.linspace(0.0, length_m, int(round(length_m / spacing_m)) + 1)
    points = np.stack([s, np.full_like(s, 1.0)], axis=1)
    return s, height(points), points


def test_a_wall_across_the_path_is_a_step_too_high_named_where_it_is():
    s, h, p = profile(lambda xy: np.where(xy[:, 0] > 6.2, 0.45, 0.0))
    step = ground_steps.first_step(s, h, p)
    assert step.distance_m == pytest.approx(6.2, abs=0.05) and step.height_m == pytest.approx(0.45)
    assert step.xy == pytest.approx((6.2, 1.0), abs=0.05)
    assert step.describe() == "a step of 0.45 m at 6.2 m along it (x 6.2, y 1.0)"
    # through the grid's bilinear lookup (the riser spread over a 5 cm cell) it is the same step
    f = field_of(lambda xy: np.where(xy[:, 0] > 6.2, 0.45, 0.0))
    step = ground_steps.first_step(s, f.heights_at(p), p)
    assert step.distance_m == pytest.approx(6.2, abs=0.06) and step.height_m == pytest.approx(0.45)
    # a drop (a ledge walked off) is one too
    drop = ground_steps.first_step(s, 0.45 - h, p)
    assert drop.height_m == pytest.approx(-0.45) and drop.describe().startswith("a drop of 0.45 m at 6.2 m")


def test_walkable_grounds_have_no_step_too_high():
    stairs = lambda xy: 0.17 * np.clip(np.floor((xy[:, 0] - 2.0) / 0.28) + 1, 0, 8)     # 8 x 0.17 x 0.28 m
    for height in (stairs, lambda xy: np.where(xy[:, 0] > 3.0, 0.20, 0.0), ramp(15.0), ramp(35.0)):
        s, h, p = profile(height)
        f = field_of(height)
        assert ground_steps.first_step(s, h, p) is None
        assert ground_steps.first_step(s, f.heights_at(p), p) is None
    # one step only a little over the limit is too high; where no face is under, it is not judged
    s, h, p = profile(lambda xy: np.where(xy[:, 0] > 3.0, 0.22, 0.0))
    assert ground_steps.first_step(s, h, p).height_m == pytest.approx(0.22)
    assert ground_steps.first_step(s, h, p, blocked=(s > 2.9) & (s < 3.1)) is None


def test_the_path_before_a_step_ends_in_a_stop_and_keeps_what_came_before():
    from core.path import MIN_LENGTH_M, path_from_points, with_arrival
    path = with_arrival(path_from_points(np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]]), speed_mode='CONSTANT',
                                         constant_speed=1.3))
    step = ground_steps.first_step(*profile(lambda xy: np.where(xy[:, 0] > 6.2, 0.45, 0.0)))
    stop_m = ground_steps.stop_distance_m(step)
    before = ground_steps.stopped_before(path, stop_m)
    assert before.length == pytest.approx(6.2 - ground_steps.STOP_BEFORE_STEP_M, abs=0.06)
    assert before.length <= stop_m + 1e-9
    assert np.array_equal(before.points, path.points[:len(before.points)])
    assert before.speed[:40] == pytest.approx(path.speed[:40])            # the walk up to it unchanged
    assert before.speed[-1] < 0.2 and np.all(np.diff(before.speed[-10:]) < 0)   # tapered to rest
    assert ground_steps.stopped_before(path, MIN_LENGTH_M - 0.1) is None
    from core.marks import Mark
    kept = ground_steps.marks_before((Mark(1, 2.0), Mark(2, 8.0)), before.length)
    assert [m.number for m in kept] == [1]
