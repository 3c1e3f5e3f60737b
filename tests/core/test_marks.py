"""core.marks: the checks of marks and the schedule that re-times the path to meet them."""

from dataclasses import replace

import numpy as np
import pytest

from core import marks as M
from core.path import path_from_points

FPS = 24.0
RANGE = (0.3, 4.1)


def straight(length_m=12.0, speed=1.4):
    x = np.linspace(0.0, length_m, 241)
    return path_from_points(np.c_[x, np.zeros_like(x)], None, speed_mode='CONSTANT', constant_speed=speed)


def mark(number, distance_m, **kw):
    return M.Mark(number=number, distance_m=distance_m, **kw)


def test_timing_marks_are_met_by_the_schedule_with_even_speed_between():
    path = straight()
    marks = (mark(1, 3.0, frame=73), mark(2, 6.0, frame=121), mark(3, 10.0, frame=241))
    timed = M.scheduled_path(path, marks, 1, FPS, RANGE)
    for m in marks:
        assert timed.time_at(m.distance_m) == pytest.approx((m.frame - 1) / FPS, abs=0.5 / FPS)
    # between marks 2 and 3 (away from the stops) one even speed: 4 m in 5 s
    middle = (timed.arclength > 6.1) & (timed.arclength < 9.9)
    assert np.ptp(timed.speed[middle]) < 1e-6
    assert timed.speed[middle][0] == pytest.approx(0.8, abs=0.01)


def test_a_hold_adds_its_time_at_the_mark_and_stops_there():
    path = straight()
    timed = M.scheduled_path(path, (mark(1, 5.0, hold_s=2.0),), 1, FPS, RANGE)
    brief = M.scheduled_path(path, (mark(1, 5.0, hold_s=1.0 / FPS),), 1, FPS, RANGE)
    assert timed.time_at(5.0) == pytest.approx(brief.time_at(5.0), abs=1e-9)      # arrives as without the hold
    assert timed.time_at(5.2) - brief.time_at(5.2) == pytest.approx(2.0 - 1.0 / FPS, abs=1e-6)
    assert timed.speed_at(5.05) < 0.2               # the matcher's gait cost asks for a stand there
    assert M.follows_clock((mark(1, 5.0, hold_s=2.0),)) and not M.follows_clock((mark(1, 5.0),))


def test_a_hold_before_a_timing_mark_is_part_of_its_time():
    path = straight()
    marks = (mark(1, 4.0, hold_s=2.0), mark(2, 8.0, frame=1 + int(10 * FPS)))
    timed = M.scheduled_path(path, marks, 1, FPS, RANGE)
    assert timed.time_at(8.0) == pytest.approx(10.0, abs=0.5 / FPS)


def test_gait_marks_set_their_segment_speed_unless_a_timing_mark_decides():
    path = straight()
    timed = M.scheduled_path(path, (mark(1, 6.0, gait='RUN'),), 1, FPS, RANGE, {'RUN': 3.2, 'WALK': 1.3})
    assert timed.speed_at(4.0) == pytest.approx(1.4)
    assert timed.speed_at(8.0) == pytest.approx(3.2)
    back = M.scheduled_path(path, (mark(1, 4.0, gait='RUN'), mark(2, 8.0)), 1, FPS, RANGE, {'RUN': 3.2})
    assert back.speed_at(6.0) == pytest.approx(3.2) and back.speed_at(9.0) == pytest.approx(1.4)   # AUTO again


def test_a_timing_the_clips_cannot_meet_says_the_speed_it_needs():
    path = straight()
    with pytest.raises(M.MarkError, match=r"Mark 2 needs 6\.\d m/s; the clips cover 0\.3-4\.1 m/s"):
        M.scheduled_path(path, (mark(1, 3.0, frame=73), mark(2, 9.0, frame=73 + 24)), 1, FPS, RANGE)
    with pytest.raises(M.MarkError, match=r"Mark 1 needs 0\.\d m/s"):
        M.scheduled_path(path, (mark(1, 3.0, frame=1 + 24 * 30),), 1, FPS, RANGE)


def test_a_timing_a_gait_mark_s_clips_cannot_travel_at_is_refused():
    """A sidestep stretch (its clips 0.6-1.7 m/s) that a timing mark makes 2+ m/s, or
    0.4 m/s; the same timing on a walk is met."""
    path = straight()
    ranges = {'SIDESTEP': (0.6, 1.7)}
    fast = (mark(1, 3.0, gait='SIDESTEP'), mark(2, 12.0, frame=1 + int(7 * FPS)))
    with pytest.raises(M.MarkError, match=r"Mark 1 asks for gait 'SIDESTEP' from 3\.0 m, but the timing of mark 2 "
                                          r"\(frame 169\) needs 2\.\d m/s there; the clips of that gait travel at "
                                          r"0\.6-1\.7 m/s: give mark 2 a later frame"):
        M.scheduled_path(path, fast, 1, FPS, RANGE, None, ranges)
    slow = (mark(1, 3.0, gait='SIDESTEP', frame=1 + int(2 * FPS)), mark(2, 6.0, frame=1 + int(9.5 * FPS)))
    with pytest.raises(M.MarkError, match=r"needs 0\.4 m/s there.*give mark 2 an earlier frame"):
        M.scheduled_path(path, slow, 1, FPS, RANGE, None, ranges)
    walk = (mark(1, 3.0), mark(2, 12.0, frame=1 + int(7 * FPS)))
    assert M.scheduled_path(path, walk, 1, FPS, RANGE, None, ranges).time_at(12.0) == pytest.approx(7.0, abs=0.05)


@pytest.mark.parametrize("marks, words", [
    ((mark(1, 3.0, frame=100), mark(2, 6.0, frame=50)), "frame order"),
    ((mark(1, 3.0, frame=1),), "Frame Start"),
    ((mark(1, 3.0, hold_s=0.01),), "shorter than one frame"),
    ((mark(1, 3.0, gait='skip'),), "no clip has"),
    ((mark(1, 3.0, facing_mode='TARGET', facing_target='Hero'),), "character itself"),
    ((mark(1, 30.0),), "path is 12.00 m long"),
])
def test_bad_marks_are_refused_with_a_clear_message(marks, words):
    with pytest.raises(M.MarkError, match=words):
        M.check(marks, 12.0, 1, FPS, character_name="Hero", tags={"walk", "run", "stand"})


# --- gaits by tags -------------------------------------------------------------------------

def test_clip_tags_come_from_the_name_and_the_measured_motion():
    from core import gait
    fps = 30
    still = np.zeros((90, 2))
    forward = np.tile([1.3, 0.0], (90, 1))
    back = np.tile([-1.2, 0.05], (90, 1))
    left = np.tile([0.05, 0.8], (90, 1))
    none = np.zeros(90)
    assert gait.clip_tags("Male2_B3_Walk", forward, none, fps) == ("walk",)
    assert gait.clip_tags("Idle_01", still, none, fps) == ("stand",)
    assert gait.clip_tags("take_007", back, none, fps) == ("walk", "backward")
    assert gait.clip_tags("take_008", left, none, fps) == ("walk", "sidestep")
    assert gait.clip_tags("take_009", np.tile([3.5, 0.0], (90, 1)), none, fps) == ("run",)
    assert gait.clip_tags("Jog_Turn", forward, np.full(90, 1.2), fps) == ("run", "turn")
    assert gait.parse_tags("Walk, run  crouch,walk") == ("walk", "run", "crouch")


def test_gait_segments_run_from_a_gait_mark_to_the_next_and_turn_the_facing():
    marks = (mark(1, 2.0, gait='BACKWARD'), mark(2, 5.0), mark(3, 8.0, gait='SIDESTEP'))
    segments = M.gait_segments(marks, 12.0)
    assert segments == ((2.0, 5.0, 'BACKWARD'), (8.0, 12.0, 'SIDESTEP'))      # mark 2 (AUTO): automatic again
    assert M.facing_turns(segments) == ((2.0, 5.0, np.pi), (8.0, 12.0, -0.5 * np.pi))
    assert M.gait_tag('SIDESTEP') == 'sidestep' and M.gait_tag('AUTO') is None
    turned = M.rotated(np.array([[1.0, 0.0]]), -0.5 * np.pi)
    assert np.allclose(turned, [[0.0, -1.0]])


def test_a_target_segment_runs_to_the_next_mark_and_faces_the_target():
    """Every mark sets the facing from its distance on: a later 'PATH' mark (the default)
    ends the stretch, as a later 'AUTO' mark ends a gait."""
    marks = (mark(1, 1.0, facing_mode='TARGET', facing_target='Car', facing_target_xy=(5.0, 3.0)),
             mark(2, 4.0, frame=0), mark(3, 7.0, facing_mode='DIRECTION', facing_angle_rad=1.0))
    (lo, hi, xy, m), = M.target_segments(marks, 10.0)
    assert (lo, hi, xy, m.number) == (1.0, 4.0, (5.0, 3.0), 1)
    (lo, hi, _, _), = M.target_segments(marks[:1] + marks[2:], 10.0)
    assert (lo, hi) == (1.0, 7.0)
    errors = M.target_facing_errors_deg([2.0, 3.0], [[5.0, 0.0], [4.0, 3.0]], [np.pi / 2, 0.0],
                                        M.target_segments(marks, 10.0))
    assert errors[0][1] == pytest.approx(0.0, abs=1e-9)


def test_a_moving_target_is_faced_where_its_track_is_at_each_time():
    track = ((0.0, 0.0, 3.0), (2.0, 4.0, 3.0))                  # 2 m/s along +x, 3 m to the left
    moving = mark(1, 0.0, facing_mode='TARGET', facing_target='Car', facing_target_xy=(0.0, 3.0),
                  facing_target_track=track)
    times, xy = M.track_of(moving)
    assert np.allclose(M.track_xy_at((times, xy), [-1.0, 1.0, 5.0]), [[0.0, 3.0], [2.0, 3.0], [4.0, 3.0]])
    # walking along x at 2 m/s facing +y: the moving target is always straight left
    fps, positions = 10.0, np.c_[np.linspace(0.0, 3.8, 20), np.zeros(20)]
    segments = M.target_segments((moving,), 10.0)
    path_s = positions[:, 0]
    (_, error), = M.target_facing_errors_deg(path_s, positions, np.full(20, np.pi / 2), segments, fps=fps)
    assert error == pytest.approx(0.0, abs=1e-6)
    (_, static), = M.target_facing_errors_deg(path_s, positions, np.full(20, np.pi / 2), segments)
    assert static > 20.0                                        # where it was at Frame Start: behind


# --- holds and the end pose facing a moving target --------------------------------------
ALONGSIDE = ((0.0, 0.0, 3.0), (10.0, 20.0, 3.0))                # 2 m/s along +x, 3 m to the left


def along_x_at(t_s):
    return np.c_[2.0 * np.asarray(t_s), np.full(np.shape(t_s), 3.0)]


def test_a_hold_faces_a_moving_target_where_it_is_during_the_hold():
    from types import SimpleNamespace
    from core.matching import FacingModel
    moving = mark(1, 5.0, hold_s=2.0, facing_mode='TARGET', facing_target='Car', facing_target_xy=(0.0, 3.0),
                  facing_target_track=ALONGSIDE)
    timed = M.scheduled_path(straight(), (moving,), 1, FPS, RANGE)
    (arrive, leave, angle, (at, track)), = M.hold_facings(timed, (moving,))
    assert arrive == pytest.approx(timed.time_at(5.0), abs=0.1) and 2.0 <= leave - arrive <= 2.3
    assert np.allclose(at, (5.0, 0.0), atol=0.05)
    to = along_x_at([arrive])[0] - at
    assert angle == pytest.approx(np.arctan2(to[1], to[0]), abs=1e-9)      # faced where it is at the arrival
    facing = M.MarkFacing(FacingModel(), M.hold_facings(timed, (moving,)))
    facing.clock_s = arrive + 0.2
    times = np.array([0.0, 0.8, 1.6])                                     # all inside the hold
    future = SimpleNamespace(path_s=np.full(3, 5.0), times_s=times, positions=np.tile(at, (3, 1)),
                             directions=np.tile([1.0, 0.0], (3, 1)))
    faced = facing.directions(future, at, 0.0)
    to = along_x_at(facing.clock_s + times) - at
    assert np.allclose(faced, to / np.linalg.norm(to, axis=1, keepdims=True), atol=1e-9)
    assert np.degrees(np.arccos(np.clip(faced[0] @ faced[-1], -1, 1))) > 10.0   # it turns with the target
    # a standing target: one fixed facing, from Frame Start's position, as before
    standing = replace(moving, facing_target_track=())
    (_, _, angle, aim), = M.hold_facings(timed, (standing,))
    assert aim is None and angle == pytest.approx(np.arctan2(3.0, -5.0), abs=0.02)


def test_the_end_pose_faces_a_moving_target_where_it_is_at_the_scheduled_arrival():
    path = straight()                                                     # 12 m at 1.4 m/s
    moving = mark(1, 6.0, facing_mode='TARGET', facing_target='Car', facing_target_xy=(0.0, 3.0),
                  facing_target_track=ALONGSIDE)
    arrival_s = path.travel_time[-1]
    assert arrival_s == pytest.approx(12.0 / 1.4, abs=0.01)
    to = along_x_at([arrival_s])[0] - (12.0, 0.0)                        # the car is 5.1 m ahead by then
    assert M.end_facing_rad(path, (moving,)) == pytest.approx(np.arctan2(to[1], to[0]), abs=1e-6)
    standing = replace(moving, facing_target_track=())
    assert M.end_facing_rad(path, (standing,)) == pytest.approx(np.arctan2(3.0, -12.0), abs=1e-9)


def test_a_scaled_rig_holds_its_facing_at_the_holds_time_on_the_match_clock():
    from core.matching import MatchSettings
    from core.retarget import path_in_capture_space
    held = mark(1, 5.0, hold_s=2.0, facing_mode='DIRECTION', facing_angle_rad=1.0)
    timed = M.scheduled_path(straight(), (held,), 1, FPS, RANGE)
    match_path = path_in_capture_space(timed, (0.0, 0.0), 2.0)           # a rig twice the capture's size
    _, facing = M.directed(MatchSettings(), None, (held,), timed, match_path, (0.0, 0.0))
    (arrive, leave, angle, aim), = facing.windows
    assert arrive == pytest.approx(match_path.time_at(2.5), abs=0.1) and 2.0 <= leave - arrive <= 2.3
    assert (angle, aim) == (1.0, None)
