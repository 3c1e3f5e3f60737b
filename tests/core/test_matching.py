"""The matching loop, inertialization, foot locking and metrics on a small synthetic
database, without Blender (the real-data checks are in tests/blender/test_bake.py)."""

import numpy as np
import pytest

from core import database, fk, footlock, matching, metrics, output, path, quat, sampling, search
from core.clip import ClipData
from test_skeleton_fk_features import leg_rig

FPS = 30.0


def walking_clip(rig, name, speed_m_s, turn_rad_s, seconds=4.0):
    """The rig carried rigidly along a circular arc (or a line), legs swinging a little."""
    frames = int(seconds * FPS) + 1
    t = np.arange(frames) / FPS
    heading = turn_rad_s * t
    step = speed_m_s / FPS * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    ground = np.concatenate([[[0.0, 0.0]], np.cumsum(step, axis=0)[:-1]])
    rest_rot = quat.from_matrix(rig.rest[:, :3, :3])
    swing = 0.4 * np.sin(2 * np.pi * 1.8 * t)                 # legs in antiphase, 1.8 Hz
    grot = np.empty((frames, rig.bone_count, 4))
    yaw = quat.from_angle_z(heading)
    for b in range(rig.bone_count):
        grot[:, b] = quat.mul(yaw, rest_rot[b])
    lateral = np.array([0.0, 1.0, 0.0])
    for upleg, sign in ((2, 1.0), (6, -1.0)):
        for b in range(upleg, upleg + 4):
            bend = quat.from_axis_angle(quat.mul_vec(yaw, lateral), sign * swing)
            grot[:, b] = quat.mul(bend, grot[:, b])
    root_head = np.concatenate([ground, np.full((frames, 1), 1.0)], axis=1)
    rotations, location = fk.inverse(rig, grot, root_head)
    return ClipData(name=name, fps=FPS, skeleton=rig, rotations=rotations, root_location=location)


@pytest.fixture(scope="module")
def db():
    rig = leg_rig()
    clips = [walking_clip(rig, f"walk_{k}", speed, turn) for k, (speed, turn) in
             enumerate([(1.3, 0.0), (1.3, 0.5), (1.3, -0.5), (1.0, 0.0), (2.0, 0.0)])]
    return database.build(clips, FPS, mirror=True)


def straight_path(length_m=8.0, speed=1.3):
    x = np.linspace(0.0, length_m, 161)
    return path.with_arrival(path.path_from_points(np.stack([x, 0 * x, 0 * x], 1), None, 'CONSTANT', speed))


def test_database_of_synthetic_clips(db):
    assert len(db.clip_names) == 10
    assert db.candidate_count == 10 * (121 - 30)
    speed = np.linalg.norm(db.root_velocity, axis=1)
    assert speed.min() > 0.9 and speed.max() < 2.1


def test_simulation_follows_a_straight_path_and_arrives(db):
    index = search.SearchIndex(db.normalised_features, db.candidate)
    p = straight_path()
    sim = matching.simulate(db, index, p, np.zeros(2), 0.0)
    assert not sim.capped and sim.stall_recoveries == 0
    error = metrics.distance_to_polyline(sim.root_position, p.points)
    assert error.mean() < 0.1
    assert np.linalg.norm(sim.root_position[-1] - p.points[-1]) < 0.75
    # The rows played are straight clips most of the time (the turning ones curve away).
    names = np.array(db.clip_names)[db.clip_index[sim.rows]]
    assert np.mean([n.startswith(("walk_0", "walk_3")) for n in names]) > 0.5


def test_off_path_start_rejoins(db):
    index = search.SearchIndex(db.normalised_features, db.candidate)
    p = straight_path(10.0)
    sim = matching.simulate(db, index, p, np.array([0.0, 1.5]), 0.0)
    error = metrics.distance_to_polyline(sim.root_position, p.points)
    assert error[0] == pytest.approx(1.5, abs=0.01)
    on_path = sim.root_position[:, 0] <= p.length   # (no stop clips: it may walk past the end)
    assert error[int(4 * FPS):][on_path[int(4 * FPS):]].max() < 0.3      # back on the path within 4 s
    assert sim.stall_recoveries == 0        # walking across to the path is not a stall


def corner_path(angle_deg, first_m=3.0, second_m=4.0, speed=1.3):
    """A straight walk along +X that turns by angle_deg (to the left) after first_m."""
    a = np.radians(angle_deg)
    corner, end = np.array([first_m, 0.0]), np.array([first_m + second_m * np.cos(a), second_m * np.sin(a)])
    xy = np.concatenate([np.linspace([0.0, 0.0], corner, 61), np.linspace(corner, end, 81)[1:]])
    return path.with_arrival(path.path_from_points(np.c_[xy, 0 * xy[:, 0]], None, 'CONSTANT', speed))


@pytest.fixture(scope="module")
def pivot_db():
    """The walks plus two clips turning on the spot (0.05 and 0 m/s): at a sharp corner
    the search cycles between their frames (and their mirrors', which turn the other way)
    and the character turns back and forth without moving on, as the ACCAD pivot clips do
    under Path Tangent facing."""
    rig = leg_rig()
    clips = [walking_clip(rig, f"walk_{k}", speed, turn) for k, (speed, turn) in
             enumerate([(1.3, 0.0), (1.3, 0.5), (1.3, -0.5), (1.0, 0.0), (2.0, 0.0)])]
    clips += [walking_clip(rig, "pivot_slow", 0.05, 1.5), walking_clip(rig, "pivot", 0.0, 2.0)]
    return database.build(clips, FPS, mirror=True)


def test_a_stall_at_a_sharp_corner_is_left_by_a_search_without_the_cycled_clips(pivot_db):
    db = pivot_db
    index = search.SearchIndex(db.normalised_features, db.candidate)
    p = corner_path(135.0)
    end = p.position_at(p.length)
    # Without stall detection (a window longer than the bake) the character never gets
    # round the corner: it turns on the spot until the cap.
    # (No repetition cost here: it alone already leaves the pivot clips, see below. No
    # stride warp: this library has no stops, and with the warp on the walk is not held
    # at the corner until the cap.)
    never = matching.MatchSettings(max_duration_s=30.0, stall_window_s=31.0, repetition_cost=0.0, stride_warp='OFF')
    stuck = matching.simulate(db, index, p, np.zeros(2), 0.0, settings=never)
    assert stuck.capped and stuck.stall_recoveries == 0
    assert np.linalg.norm(stuck.root_position[-1] - end) > 2.0
    assert stuck.path_s[-1] < 0.5 * p.length
    # With it (the defaults): a stall is seen after stall_window_s and left, and the walk finishes.
    settings = matching.MatchSettings(max_duration_s=30.0, repetition_cost=0.0)
    sim = matching.simulate(db, index, p, np.zeros(2), 0.0, settings=settings)
    assert not sim.capped and 1 <= sim.stall_recoveries <= 2
    assert np.linalg.norm(sim.root_position[-1] - end) < 0.75
    assert len(sim.rows) < 15 * FPS
    # Never twice stall_window_s without stall_progress_m of progress.
    window = int(2 * settings.stall_window_s * FPS)
    asks = p.speed_at(sim.path_s) > settings.stall_min_speed_m_s
    gained = sim.path_s[window:] - sim.path_s[:-window]
    assert np.all((gained >= settings.stall_progress_m) | ~asks[:-window])
    # With every default (the repetition cost too) the walk finishes as well.
    full = matching.simulate(db, index, p, np.zeros(2), 0.0, settings=matching.MatchSettings(max_duration_s=30.0))
    assert not full.capped and np.linalg.norm(full.root_position[-1] - end) < 0.75


def test_assembled_pose_is_continuous_and_feet_stay_on_their_height(db):
    rig = leg_rig()
    index = search.SearchIndex(db.normalised_features, db.candidate)
    sim = matching.simulate(db, index, straight_path(), np.zeros(2), 0.0)
    baked = output.assemble(db, sim, rig, np.eye(4), halflife_s=0.1)
    assert baked.rotations.shape == (len(sim.rows), rig.bone_count, 4)
    accel = metrics.max_joint_acceleration(baked.world_positions, 0, FPS)
    assert np.isfinite(accel) and accel < 150.0
    locked = footlock.lock_feet(db, baked, rig, np.eye(4))
    tips = rig.tails(locked.world_rotations, locked.world_positions)[:, [5, 9]]
    expected = np.stack([sampling.gaussian_smooth(db.toe_height[sim.rows, k], footlock.HEIGHT_SMOOTHING_FRAMES)
                         for k in range(2)], axis=1)
    # Toe tips sit where the source had them (nothing hovers); this rig's straight legs
    # cannot always reach, hence the looser maximum.
    assert np.median(np.abs(tips[..., 2] - expected)) < 0.005
    assert np.abs(tips[..., 2] - expected).max() < 0.03


def test_inertialization_has_no_pop_at_a_jump(db):
    rows = np.concatenate([np.arange(10, 40), np.arange(db.clip_starts[4] + 50, db.clip_starts[4] + 80)])
    local, rel_pos, rel_rot = __import__("core.inertialize", fromlist=["x"]).inertialized_pose(db, rows, [30], 0.1)
    step = np.linalg.norm(quat.to_scaled_angle_axis(quat.abs(quat.mul(local[1:], quat.inv(local[:-1])))), axis=-1)
    raw = db.rotations[rows].astype(np.float64)
    raw_step = np.linalg.norm(quat.to_scaled_angle_axis(quat.abs(quat.mul(raw[1:], quat.inv(raw[:-1])))), axis=-1)
    # The raw jump between the clips is much larger than any inertialized frame-to-frame step.
    assert raw_step[29, 1:].max() > 3 * step[29, 1:].max()
    assert step[:, 1:].max() < 0.2


def test_the_automatic_cap_follows_the_path(db):
    """Max Length 0 (the default): the cap is the longer of the path's duration at its own
    speeds and its length at the database's slowest walk, with a margin, for any length."""
    index = search.SearchIndex(db.normalised_features, db.candidate)
    slowest = matching.slowest_walk_m_s(db)
    settings = matching.MatchSettings()
    assert settings.max_duration_s == 0.0
    for length, speed in ((5.0, 1.4), (800.0, 1.4), (50.0, 0.3)):
        p = path.path_from_points(np.array([[0.0, 0.0, 0.0], [length, 0.0, 0.0]]), speed_mode='CONSTANT',
                                         constant_speed=speed)
        cap = matching.automatic_max_duration_s(p, db, settings)
        need = max(length / speed, length / slowest)
        assert need * (1 + settings.max_duration_margin) < cap <= need * 1.3 + settings.max_duration_extra_s
    p = path.path_from_points(np.array([[0.0, 0.0, 0.0], [6.0, 0.0, 0.0]]), speed_mode='CONSTANT', constant_speed=1.2)
    sim = matching.simulate(db, index, p, np.zeros(2), 0.0, settings=matching.MatchSettings(max_duration_s=1.0))
    assert sim.capped and sim.end_reason == 'cap' and sim.max_duration_s == 1.0 and len(sim.rows) == 30
    sim = matching.simulate(db, index, p, np.zeros(2), 0.0)
    assert not sim.capped and sim.max_duration_s == pytest.approx(matching.automatic_max_duration_s(p, db))


@pytest.fixture(scope="module")
def slow_db():
    """Walks of 1.0 m/s only (straight and turning), none that stops: a thin library."""
    rig = leg_rig()
    clips = [walking_clip(rig, f"walk_{k}", 1.0, turn) for k, turn in enumerate([0.0, 0.4, -0.4])]
    return database.build(clips, FPS, mirror=True)


def test_the_stride_warp_keeps_the_drawn_speed_and_stops_at_the_end_without_stop_clips(slow_db):
    """Drawn at 1.3 m/s, the library's 1.0 m/s walks play at about 0.77 of it and walk on
    past the end; warped (core.stride_warp, AUTO for a library without stops) the root keeps
    within the suite's 20% of the drawn speed and comes to rest at the end."""
    db = slow_db
    index = search.SearchIndex(db.normalised_features, db.candidate)
    p = straight_path(10.0, speed=1.3)
    runs = {mode: matching.simulate(db, index, p, np.zeros(2), 0.0, settings=matching.MatchSettings(stride_warp=mode))
            for mode in ('OFF', 'AUTO')}
    ratios = {}
    for mode, sim in runs.items():
        moving = (np.arange(len(sim.rows)) >= FPS) & (sim.path_s < p.length - 1.5)
        speed = metrics.smoothed_speed(sim.root_position, FPS)[moving].mean()
        ratios[mode] = speed / p.speed_at(sim.path_s[moving]).mean()
    assert ratios['OFF'] < 0.8 and 0.88 < ratios['AUTO'] < 1.1, ratios
    assert runs['OFF'].end_reason == 'walked_past_end' and np.all(runs['OFF'].stride_scale == 1.0)
    warped = runs['AUTO']
    assert warped.end_reason == 'arrived' and np.linalg.norm(warped.root_position[-1] - p.points[-1]) < 0.5
    assert warped.stride_scale.max() <= 1.3 + 1e-9 and warped.stride_scale[-1] < 0.2
    # The scale changes smoothly: the root's speed has no step (no pop); at 1 m/s a
    # change of 0.1 a frame is 3 m/s^2, the stop's braking included.
    assert np.max(np.abs(np.diff(warped.stride_scale))) < 0.1
