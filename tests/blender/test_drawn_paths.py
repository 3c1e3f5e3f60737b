"""Paths drawn the way animators draw them (issue 24), baked through the operator on the
bundled ACCAD database and read back from Blender (frame_set) at 30 fps: a pause held in
the stroke, a timing mark at the path's end, gait and facing marks."""

import bpy
import numpy as np
import pytest

from devkit import directing as bench_directing, goals, harness, path_suite

FPS = 30
PAUSE_S = 2.0
PAUSE_STANDS_S = (1.0, PAUSE_S + 1.0)   # a drawn 2 s pause stands at least 1 s, and not much past it


@pytest.fixture(scope="module")
def world(addon):
    db = harness.sample_scene(addon, FPS)
    target = harness.make_character()
    ad = target.animation_data
    settings = bpy.context.scene.motion_matching
    settings.speed_mode, settings.frame_start = 'DRAWN', 1
    return target, db, (ad.action, ad.action_slot)


@pytest.fixture(params=["TANGENT", "PACE"])
def facing(request, world):
    settings = bpy.context.scene.motion_matching
    settings.direction_mode = request.param
    yield request.param
    settings.direction_mode = 'TANGENT'


def bake_read_back(addon, world):
    """(world heads (T, B, 3) read back at the scene rate, the BakeResult); the target's
    standing clip put back."""
    target, db, start = world
    return harness.baked_and_read(addon, target, db.bone_names, restore=start)


def drawn(addon, world, points, times):
    """The scene's path: points (N, 2) in the character's frame with drawing times (N,)."""
    target = world[0]
    position, heading = harness.character_start(addon, target)
    return harness.make_path(addon, path_suite.place(points, position, heading), times)


def test_a_pause_drawn_into_the_stroke_stands_and_its_joins_do_not_pop(addon, world, facing):
    """Walk, hold the pen still for 2 s, draw on: the character stands about those 2 s
    where the pen stood (5 m along), and walks on without a pop."""
    _, db, _ = world
    drawn(addon, world, *path_suite.paused(PAUSE_S))
    heads, result = bake_read_back(addon, world)
    hips = heads[:, db.roles["hips"], :2]
    stood_s, first, last = bench_directing.longest_stand(hips, FPS)
    assert PAUSE_STANDS_S[0] <= stood_s <= PAUSE_STANDS_S[1], stood_s
    where = harness.progress_along(addon, result.path, hips[first:last + 1])
    assert np.all(np.abs(where - 5.0) < 0.5), (where.min(), where.max())
    join_frames = int(bench_directing.PAUSE_JOIN_S * FPS)
    join = heads[max(first - join_frames, 0):last + join_frames]
    accel = addon.core.metrics.max_joint_acceleration(join, db.roles["hips"], FPS)
    assert accel <= goals.MAX_JOINT_ACCELERATION_M_S2, accel
    assert result.simulation.arrived


def straight(addon, world, length_m, marks=()):
    """An untimed straight path of length_m in front of the character with `marks`
    [(distance, {prop: value})] added through the operator (bench_directing.straight)."""
    return bench_directing.straight(addon, harness, world[0], length_m, marks, name="Suite Path")


@pytest.fixture
def constant_speed(world):
    settings = bpy.context.scene.motion_matching
    settings.speed_mode = 'CONSTANT'
    yield
    settings.speed_mode = 'DRAWN'


END_MARK_FRAME = 260
ARRIVAL_FRAMES = 2.0           # the directing issue's tolerances for a timing mark
ARRIVAL_M = 0.2


def test_a_timing_mark_at_the_path_end_is_met_on_time(addon, world, constant_speed):
    """A 16 m walk with a timing mark at its end at frame 260: the character comes to a
    stand at the mark's point at that frame (within 2 frames and 20 cm), not before."""
    _, db, _ = world
    straight(addon, world, 16.0, [(16.0, dict(frame=END_MARK_FRAME))])
    heads, result = bake_read_back(addon, world)
    hips = heads[:, db.roles["hips"], :2]
    start = bpy.context.scene.motion_matching.frame_start
    end = result.path.position_at(result.path.length)
    # the final stand: the last run of still frames, from where it begins
    moving = np.flatnonzero(np.linalg.norm(np.gradient(hips, axis=0), axis=1) * FPS >= bench_directing.STILL_M_S)
    stands_at = start + int(moving[-1]) + 1
    assert abs(stands_at - END_MARK_FRAME) <= ARRIVAL_FRAMES, stands_at
    at_mark = hips[END_MARK_FRAME - start]
    assert np.linalg.norm(at_mark - end) <= ARRIVAL_M, np.linalg.norm(at_mark - end)
    # the matched root, as the directing tests measure a timing mark
    sim = result.simulation
    marks = addon.bridge.request.from_scene(bpy.context.scene).marks
    [(late_frames, off_m)] = addon.core.marks.arrival_errors(sim.path_s, db.fps, marks, start, FPS,
                                                             sim.root_position, result.path)
    assert abs(late_frames) <= ARRIVAL_FRAMES and off_m <= ARRIVAL_M, (late_frames, off_m)


MARK_AT_M = 3.0


@pytest.mark.parametrize("mark", [dict(gait='BACKWARD'), dict(gait='SIDESTEP'), dict(facing_mode='TARGET')],
                         ids=["backward", "sidestep", "target"])
def test_gait_and_facing_marks_still_arrive(addon, world, facing, constant_speed, mark):
    """A 12 m walk with one mark at 3 m: backward, sidestep, or facing an Empty 3 m to the
    side, to the end. The clips can do each: the bake arrives at the path's end, and the
    keyed hips stay on the path."""
    target, db, _ = world
    car = bench_directing.car_beside(addon, harness, target, "Side Empty", along_m=MARK_AT_M, left_m=3.0) \
        if mark.get('facing_mode') == 'TARGET' else None
    try:
        straight(addon, world, 12.0, [(MARK_AT_M, dict(mark, facing_target=car) if car else mark)])
        heads, result = bake_read_back(addon, world)
    finally:
        if car is not None:
            bpy.data.objects.remove(car)
    figures = result.figures
    assert result.simulation.end_reason == 'arrived', (figures["end_reason"], figures["end_distance_m"])
    assert figures["end_distance_m"] <= goals.END_DISTANCE_M, figures["end_distance_m"]
    assert figures["path_error_max_m"] <= goals.PATH_ERROR_MAX_M, figures["path_error_max_m"]


def test_a_gait_its_clips_cannot_travel_at_is_refused_before_the_bake(addon, world, constant_speed):
    """A sidestep from 3 m whose timing at the end of a 12 m path (7 s) asks for over
    2 m/s (the sidestep clips go up to 1.7 m/s): refused with the reason, nothing baked."""
    straight(addon, world, 12.0, [(MARK_AT_M, dict(gait='SIDESTEP')), (12.0, dict(frame=1 + 7 * FPS))])
    actions = len(bpy.data.actions)
    with pytest.raises(RuntimeError, match=r"Mark 1 asks for gait 'SIDESTEP' from 3\.0 m, but the timing of mark 2 "
                                           r"\(frame 211\) needs \d\.\d m/s there; the clips of that gait travel at "
                                           r"0\.\d-1\.\d m/s: give mark 2 a later frame, or pick another gait"):
        bpy.ops.motion_matching.bake()
    assert len(bpy.data.actions) == actions


RUNNING_PATHS = {
    # a running S-curve: 3 m/s, radius about 4 m at its bends (a sine of amplitude A and
    # wavelength L bends at radius L^2 / (4 pi^2 A))
    "running_s_curve": lambda: path_suite.s_curve(20.0, 2.53, 3.0),
    # a slow walk that speeds up to a run on a straight path (the suite's)
    "slow_then_fast": path_suite.slow_then_fast,
}


@pytest.mark.parametrize("name", sorted(RUNNING_PATHS))
def test_running_curves_and_a_walk_into_a_run_do_not_pop(addon, world, facing, name):
    """No joint accelerates relative to the hips faster than the pop limit, read back."""
    _, db, _ = world
    drawn(addon, world, *RUNNING_PATHS[name]())
    heads, result = bake_read_back(addon, world)
    assert result.simulation.arrived
    accel = addon.core.metrics.max_joint_acceleration(heads, db.roles["hips"], FPS)
    assert accel <= goals.MAX_JOINT_ACCELERATION_M_S2, (name, accel)
