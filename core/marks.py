"""Marks along the path: arrive at a frame, hold for seconds, change gait, face a way.

A mark sits at a distance along the path (metres of arc length). The bridge reads the
path object's marks once into frozen `Mark` records (bridge.request); this module checks
them (`check`) and re-times the path so that it meets them (`scheduled_path`):

- a timing mark (frame > 0) is reached at its frame: the path's speed between two timing
  marks is one even cruise speed, found so that the travel time (with the accelerations
  out of stops and the decelerations into them, and the holds in between) equals the
  marked time; a cruise speed outside the speeds the clips cover is refused;
- a hold stands still at its mark for hold_s seconds (a pause in the drawing, core.path's
  Path.pauses, is one too): the path's travel time jumps by hold_s at the mark (the
  speed there drops to the walking-pace floor of a stop), and the speed tapers into and
  out of the stop at ACCEL_M_S2;
- a gait mark from its distance on asks for that gait's typical speed (where no timing
  mark decides the speed), up to the next mark: every mark sets the gait from its
  distance on, and a mark with 'AUTO' returns the search and the speed to automatic (the
  drawn or path speed, no tag bias). To keep a gait past a timing mark or a hold, give
  that mark the same gait.

A path with timing marks or holds is followed by the clock (core.matching's
MatchSettings.follow_clock): the future trajectory is read from where the schedule is at
the current time, not from where the character is, so a late character catches up and
a hold ends on time.
"""

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .errors import MotionMatchingError
from .gait import gait_tag, travel_speeds
from .path import ARRIVAL_DECEL_M_S2, Path, cumulative_travel_time, hold_samples, nearest_sample, stop_taper, \
    with_holds

GAITS = ('AUTO', 'WALK', 'RUN', 'BACKWARD', 'SIDESTEP')
FACING_MODES = ('PATH', 'TARGET', 'DIRECTION')

# --- schedule tunables ------------------------------------------------------------------
ACCEL_M_S2 = ARRIVAL_DECEL_M_S2   # speed-up out of a stop and slow-down into one (core.path's arrival; its
                                  # STOP_SPEED_M_S and START_SPEED_M_S: a stop's speed and the first step's)
CRUISE_SEARCH_M_S = (0.01, 50.0)   # bracket of the cruise-speed bisection
CRUISE_ITERATIONS = 60


class MarkError(MotionMatchingError):
    """A mark the bake cannot meet; the message names the mark and how to fix it."""


@dataclass(frozen=True)
class Mark:
    """One mark, in SI units.

    number: its 1-based place in the panel's list (for messages).
    distance_m: arc length along the path, metres.
    frame: scene frame to arrive at, 0 for none.
    hold_s: seconds to stand at the mark (0: no hold).
    gait: 'AUTO', 'WALK', 'RUN', 'BACKWARD', 'SIDESTEP' or a clip tag, from here on.
    facing_mode: 'PATH', 'TARGET' or 'DIRECTION', from here on.
    facing_target: name of the object faced ('' for none); facing_target_xy: its ground
        position (2,) at Frame Start, metres, or None; facing_target_track: where a moving
        target is, ((seconds from Frame Start, x, y), ...) once per scene frame (a keyed one
        up to its last key, one moved by a parent, constraint, driver or NLA over the frames
        bridge.request.track_frames reads; it stays at the last after), else () (it stays
        at facing_target_xy).
    facing_angle_rad: world facing for 'DIRECTION', radians, 0 = +X, counter-clockwise.
    """
    number: int
    distance_m: float
    frame: int = 0
    hold_s: float = 0.0
    gait: str = 'AUTO'
    facing_mode: str = 'PATH'
    facing_target: str = ''
    facing_target_xy: Optional[tuple] = None
    facing_angle_rad: float = 0.0
    facing_target_track: tuple = ()

    @property
    def timed(self):
        return self.frame > 0


def along_path(marks):
    """The marks sorted by distance along the path (ties keep the list order)."""
    return sorted(marks, key=lambda m: (m.distance_m, m.number))


def follows_clock(marks):
    """True when the marks ask for a schedule (timing or holds) the bake follows by the clock."""
    return any(m.timed or m.hold_s > 0.0 for m in marks)


def mark_time_s(mark, frame_start, scene_fps):
    """Seconds from Frame Start to the mark's frame."""
    return (mark.frame - frame_start) / scene_fps


# --- checks -----------------------------------------------------------------------------

def check(marks, path_length_m, frame_start, scene_fps, character_name=None, tags=None):
    """Raise MarkError for the first mark that cannot be baked.

    path_length_m: the path's length (metres); frame_start, scene_fps: the bake's;
    character_name: the target's name (a mark may not face it); tags: the gait tags the
    database's clips have (None: not checked)."""
    frame_s = 1.0 / scene_fps
    for m in marks:
        if not 0.0 <= m.distance_m <= path_length_m + 1e-6:
            raise MarkError(f"Mark {m.number} is at {m.distance_m:.2f} m but the path is {path_length_m:.2f} m "
                            f"long: set its Distance to at most {path_length_m:.2f} m or remove it")
        if m.timed and m.frame <= frame_start:
            raise MarkError(f"Mark {m.number} is timed at frame {m.frame}, "
                            f"{'at' if m.frame == frame_start else 'before'} Frame Start ({frame_start}): give it "
                            f"a later frame, or 0 for no timing")
        if 0.0 < m.hold_s < frame_s - 1e-9:
            raise MarkError(f"Mark {m.number} holds {m.hold_s:.3f} s, shorter than one frame ({frame_s:.3f} s at "
                            f"{scene_fps:g} fps): hold at least one frame, or 0 for no hold")
        if m.hold_s < 0.0:
            raise MarkError(f"Mark {m.number} holds {m.hold_s:.2f} s: a hold cannot be negative")
        if m.facing_mode not in FACING_MODES:
            raise MarkError(f"Mark {m.number}: unknown facing '{m.facing_mode}' (use {', '.join(FACING_MODES)})")
        if m.facing_mode == 'TARGET':
            if not m.facing_target:
                raise MarkError(f"Mark {m.number} faces a target but has none: pick the object to face")
            if character_name is not None and m.facing_target == character_name:
                raise MarkError(f"Mark {m.number} faces the character itself ('{character_name}'): pick another "
                                f"object to face")
        if tags is not None and m.gait != 'AUTO' and m.gait.lower() not in tags:
            shown = ", ".join(sorted(tags)) or "none"
            raise MarkError(f"Mark {m.number} asks for gait '{m.gait}', which no clip has (the clips' tags: "
                            f"{shown}): pick one of those or tag a clip in the Database panel")
    timed = [m for m in along_path(marks) if m.timed]
    for before, after in zip(timed, timed[1:]):
        if after.frame <= before.frame:
            raise MarkError(f"Mark {after.number} (frame {after.frame}) lies after mark {before.number} "
                            f"(frame {before.frame}) along the path but is not later in time: the timing marks "
                            f"must come in frame order along the path")


# --- the schedule ---------------------------------------------------------------------

def gait_speeds_along(path, marks, gait_speed_m_s):
    """(N,) the path's speed with each gait segment's (gait_segments) typical speed
    (gait_speed_m_s: gait -> m/s); 'AUTO' stretches and a gait without a typical speed
    keep the path's speed."""
    speed = path.speed.copy()
    for lo, hi, gait in gait_segments(marks, path.length):
        typical = (gait_speed_m_s or {}).get(gait)
        if typical is not None:
            end = hi if hi < path.length else np.inf
            speed[(path.arclength >= lo - 1e-9) & (path.arclength < end)] = typical
    return speed


def segment_time_s(arclength, speed):
    """Seconds to travel arclength (n,) at speed (n,) (trapezoidal pace, as core.path)."""
    return float(cumulative_travel_time(arclength, speed)[-1]) if len(arclength) > 1 else 0.0


def cruise_speed(arclength, taper, duration_s):
    """The even speed c (m/s) with travel time of min(c, taper) over arclength = duration_s,
    by bisection; inf when even an unbounded cruise is too slow."""
    lo, hi = CRUISE_SEARCH_M_S
    if segment_time_s(arclength, np.minimum(hi, taper)) > duration_s:
        return np.inf
    for _ in range(CRUISE_ITERATIONS):
        mid = 0.5 * (lo + hi)
        if segment_time_s(arclength, np.minimum(mid, taper)) > duration_s:
            lo = mid
        else:
            hi = mid
    return hi


def scheduled_path(path, marks, frame_start, scene_fps, speed_range_m_s, gait_speed_m_s=None,
                   gait_speed_range_m_s=None):
    """The Path re-timed to meet `marks` (see the module docstring).

    path: the core Path with its speeds (drawn or constant, clamped, paced; no arrival
    taper needed: the schedule tapers into the end itself). speed_range_m_s: (slowest,
    fastest) the clips cover. gait_speed_m_s: gait -> typical speed (m/s) in the database;
    gait_speed_range_m_s: gait -> (slowest, fastest) m/s its clips travel at
    (gait_speed_ranges). Raises MarkError when a timing needs a cruise speed outside
    speed_range_m_s, or one a gait mark's clips cannot travel at on its stretch
    (check_gait_speeds), or the holds before a timing mark leave no time to walk."""
    marks = along_path(marks)
    s = path.arclength
    # the holds: the marks' and the drawing's pauses (core.path), stops of the schedule alike
    holds = [(m.distance_m, m.hold_s) for m in marks if m.hold_s > 0.0] + list(path.pauses)
    stops = [0.0, path.length] + [distance for distance, _ in holds]
    taper = stop_taper(s, stops, ACCEL_M_S2)
    speed = np.minimum(gait_speeds_along(path, marks, gait_speed_m_s), taper)
    hold_index = hold_samples(path, holds)
    lo_m_s, hi_m_s = speed_range_m_s
    start_i, start_t = 0, 0.0
    for m in (m for m in marks if m.timed):
        end_i = nearest_sample(path, m.distance_m)
        if end_i <= start_i:
            start_t = mark_time_s(m, frame_start, scene_fps)
            continue
        held = sum(h for i, h in hold_index.items() if start_i <= i < end_i)
        duration = mark_time_s(m, frame_start, scene_fps) - start_t - held
        if duration <= 0.0:
            raise MarkError(f"Mark {m.number} (frame {m.frame}) leaves no time to walk there: the holds before "
                            f"it last {held:.1f} s of the {held + duration:.1f} s to it: give it a later frame or "
                            f"shorten the holds")
        piece = slice(start_i, end_i + 1)
        cruise = cruise_speed(s[piece], taper[piece], duration)
        if not lo_m_s - 1e-6 <= cruise <= hi_m_s + 1e-6:
            needs = (s[end_i] - s[start_i]) / duration if not np.isfinite(cruise) else cruise
            raise MarkError(f"Mark {m.number} needs {needs:.1f} m/s; the clips cover {lo_m_s:.1f}-{hi_m_s:.1f} m/s: "
                            + ("give it a later frame" if needs > hi_m_s else
                               "give it an earlier frame or add a hold before it"))
        speed[piece] = np.minimum(cruise, taper[piece])
        check_gait_speeds(path, marks, speed, piece, m, gait_speed_range_m_s or {})
        start_i, start_t = end_i, mark_time_s(m, frame_start, scene_fps)
    speed = with_holds(s, speed, hold_index)
    return Path(points=path.points, arclength=s, speed=speed, timed=path.timed, length=path.length,
                pauses=path.pauses)


GAIT_SPEED_PERCENTILES = (5.0, 95.0)   # a gait's clips travel at the speeds between these percentiles of theirs
GAIT_SPEED_MARGIN = 0.15               # a schedule this fraction beyond them is still met (the pull toward the path)


def gait_speed_ranges(db, gaits, percentiles=GAIT_SPEED_PERCENTILES):
    """gait -> (slowest, fastest) m/s its clips travel at (core.gait.travel_speeds, between
    the percentiles), for each gait in `gaits` other than 'AUTO' that has such frames."""
    out = {}
    for gait in set(gaits) - {'AUTO'}:
        speeds = travel_speeds(db, gait)
        if len(speeds):
            out[gait] = tuple(float(v) for v in np.percentile(speeds, percentiles))
    return out


def check_gait_speeds(path, marks, speed, piece, timing, ranges, margin=GAIT_SPEED_MARGIN):
    """MarkError when the schedule `speed` (N,) m/s on the samples `piece` (a slice: the
    stretch before timing mark `timing`) asks a gait mark's stretch for a speed its clips
    cannot travel at: faster than its range (ranges: gait -> (slowest, fastest) m/s), by
    more than `margin`, or (where the timing alone makes it slow) slower."""
    s = path.arclength[piece]
    v = speed[piece]
    ordered = along_path(marks)
    ends = [m.distance_m for m in ordered[1:]] + [path.length]
    for mark, end in zip(ordered, ends):
        if mark.gait not in ranges:
            continue
        inside = (s > mark.distance_m + 1e-9) & (s < end - 1e-9)      # its ends belong to the stretches beside
        if not np.any(inside):
            continue
        slowest, fastest = ranges[mark.gait]
        needs = float(np.max(v[inside]))
        if needs > fastest * (1.0 + margin):
            advice = f"give mark {timing.number} a later frame" if timing is not mark else "give it a later frame"
        elif needs < slowest * (1.0 - margin):
            advice = f"give mark {timing.number} an earlier frame" if timing is not mark else \
                "give it an earlier frame"
        else:
            continue
        raise MarkError(f"Mark {mark.number} asks for gait '{mark.gait}' from {mark.distance_m:.1f} m, but the timing "
                        f"of mark {timing.number} (frame {timing.frame}) needs {needs:.1f} m/s there; the clips of "
                        f"that gait travel at {slowest:.1f}-{fastest:.1f} m/s: {advice}, or pick another gait")


def arrival_errors(path_s, fps, marks, frame_start, scene_fps, positions_xy=None, path=None):
    """Per timing mark (along the path): (frames late at the scene rate, metres from the
    mark's position at its frame). path_s (T,) progress per simulated frame at `fps`;
    positions_xy (T, 2) and path give the distance (else nan)."""
    out = []
    path_s = np.asarray(path_s, dtype=np.float64)
    for m in (m for m in along_path(marks) if m.timed):
        reached = np.flatnonzero(path_s >= m.distance_m - 1e-6)
        t_reached = reached[0] / fps if len(reached) else np.inf
        late_frames = (t_reached - mark_time_s(m, frame_start, scene_fps)) * scene_fps
        distance = np.nan
        if positions_xy is not None and path is not None:
            k = int(np.clip(round(mark_time_s(m, frame_start, scene_fps) * fps), 0, len(positions_xy) - 1))
            distance = float(np.linalg.norm(positions_xy[k] - path.position_at(m.distance_m)))
        out.append((float(late_frames), distance))
    return out


def nearest_distance_m(path, position_xy):
    """Arc length (metres) of the path sample nearest to position_xy (2,) (a mark placed at
    the 3D cursor snaps there)."""
    d = np.linalg.norm(path.points - np.asarray(position_xy, dtype=np.float64)[:2], axis=1)
    return float(path.arclength[int(np.argmin(d))])


def insertion_index(distances_m, distance_m):
    """Where a mark at distance_m goes in a list kept in order along the path."""
    return int(np.searchsorted(np.asarray(distances_m, dtype=np.float64), distance_m, side='right'))


# --- facing at holds and at the end -----------------------------------------------------

def facing_of(mark, at_xy, time_s=None):
    """World facing angle (radians) a mark asks for at ground point at_xy (2,), or None
    for 'PATH' (and for a target at that very point). A moving target (its track) is
    faced where it is time_s seconds after Frame Start (None: where it is at Frame Start)."""
    if mark.facing_mode == 'DIRECTION':
        return float(mark.facing_angle_rad)
    if mark.facing_mode == 'TARGET' and mark.facing_target_xy is not None:
        goal, track = mark.facing_target_xy, track_of(mark)
        if track is not None and time_s is not None:
            goal = track_xy_at(track, [time_s])[0]
        to = np.asarray(goal, dtype=np.float64) - np.asarray(at_xy, dtype=np.float64)
        if np.linalg.norm(to) > 1e-6:
            return float(np.arctan2(to[1], to[0]))
    return None


def end_facing_rad(path, marks):
    """The facing (radians) the end pose takes: the last mark's (along the path) that asks
    for one, or None (the bake keeps the heading it arrives with). A moving target is
    faced where it is at the scheduled arrival (the path's travel time to its end); the
    end pose keeps that facing after."""
    arrival_s = float(path.travel_time[-1])
    for m in reversed(along_path(marks)):
        angle = facing_of(m, path.position_at(path.length), arrival_s)
        if angle is not None:
            return angle
    return None


def hold_facings(path, marks):
    """[(arrive_s, leave_s, angle_rad, aim)] on the schedule `path` (core.marks.scheduled_path)
    for every hold whose mark asks for a facing: angle_rad is the facing at the arrival;
    aim is None for a fixed facing, else (the hold's ground point (2,), the target's track
    ((T,) s, (T, 2) m)) for a moving target, faced where it is at each time of the hold."""
    out = []
    for m in along_path(marks):
        at = path.position_at(m.distance_m)
        i = nearest_sample(path, m.distance_m)
        arrive = float(path.travel_time[i])
        angle = facing_of(m, at, arrive)
        if m.hold_s > 0.0 and angle is not None:
            leave = min(i + 2, len(path.arclength) - 1)
            track = track_of(m) if m.facing_mode == 'TARGET' else None
            out.append((arrive, float(path.travel_time[leave]), angle, None if track is None else (at, track)))
    return out


class MarkFacing:
    """A facing model (core.matching.FacingModel) around another: during a hold with a
    facing (hold_facings, seconds on the schedule's clock) the future faces that way (a
    moving target where it is at each future time); on a
    backward or sidestep segment (facing_turns, metres along the path) it faces turned
    from the travel; on a target's segment (target_segments) each future point faces the
    target; elsewhere it is the inner model's."""

    def __init__(self, inner, windows=(), turns=(), targets=()):
        self.inner, self.windows, self.turns, self.clock_s = inner, list(windows), list(turns), 0.0
        self.targets = list(targets)            # ((from_m, to_m, (x, y), track or None), ...) facing that point

    def reset(self, position, heading):
        self.clock_s = 0.0
        self.inner.reset(position, heading)

    def update(self, position, heading, velocity_world, dt):
        self.clock_s += dt
        self.inner.update(position, heading, velocity_world, dt)

    def directions(self, future, position, heading):
        travel = np.array(future.directions, dtype=np.float64)      # the trajectory's own (its tangent)
        directions = np.array(self.inner.directions(future, position, heading), dtype=np.float64)
        path_s = np.asarray(future.path_s, dtype=np.float64)
        t = self.clock_s + np.asarray(future.times_s, dtype=np.float64)
        for lo_m, hi_m, angle in self.turns:
            # turned from the travel, not from the inner model's facing: the pace network
            # continues the motion it sees, and walking backward it already predicts the
            # half turn (turned again, the query asked to face forward: a stall)
            inside = (path_s >= lo_m) & (path_s < hi_m)
            directions[inside] = rotated(travel[inside], angle)
        for lo_m, hi_m, xy, track in self.targets:
            inside = (path_s >= lo_m) & (path_s < hi_m)
            goal = xy if track is None else track_xy_at(track, t[inside])
            directions[inside] = toward(np.asarray(future.positions)[inside], goal, directions[inside])
        for arrive_s, leave_s, angle, aim in self.windows:
            inside = (t >= arrive_s) & (t <= leave_s)
            directions[inside] = (np.cos(angle), np.sin(angle))
            if aim is not None:                 # a moving target: where it is at each future time
                at_xy, track = aim
                directions[inside] = toward(at_xy, track_xy_at(track, t[inside]), directions[inside])
        return directions

    def details(self, future):
        return self.inner.details(future)


# --- gaits by tags --------------------------------------------------------------------------
GAIT_FACING_RAD = {'BACKWARD': np.pi, 'SIDESTEP': -0.5 * np.pi}   # facing relative to the travel


def gait_segments(marks, length_m):
    """((from_m, to_m, gait), ...) along the path: each mark with a gait other than 'AUTO'
    from its distance to the next mark (or the end). Every mark sets the gait from its
    distance on: one with 'AUTO' ends the segment before it (automatic from there)."""
    ordered = along_path(marks)
    ends = [m.distance_m for m in ordered[1:]] + [length_m]
    return tuple((float(m.distance_m), float(end), m.gait) for m, end in zip(ordered, ends)
                 if m.gait != 'AUTO' and end > m.distance_m)


def facing_turns(segments):
    """((from_m, to_m, radians), ...): the facing relative to the travel direction the
    segments' gaits ask for (backward: half a turn; sidestep: a quarter, travelling left)."""
    return tuple((lo, hi, GAIT_FACING_RAD[g]) for lo, hi, g in segments if g in GAIT_FACING_RAD)


def rotated(directions, angle_rad):
    """Unit ground directions (K, 2) turned by angle_rad (scalar or (K,)) counter-clockwise."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    x, y = directions[..., 0], directions[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1)


# --- facing a target while travelling ----------------------------------------------------
TARGET_FACING_LIMIT_DEG = 20.0   # mean facing error while facing a target; above it the bake warns
TARGET_CORRECTION_FACTOR = 5.0   # facing a target, the root's pull toward the path is this much stronger
                                 # (the sidestep and backward clips drift off a straight line, and the
                                 # feet's lock moves the body back toward their plants)


def target_segments(marks, length_m):
    """((from_m, to_m, (x, y), mark), ...): each 'TARGET' mark's stretch of the path, up to
    the next mark (every mark sets the facing from its distance on, 'PATH' included, as
    every mark sets the gait) or the end."""
    facing = along_path(marks)
    ends = [m.distance_m for m in facing[1:]] + [length_m]
    return tuple((float(m.distance_m), float(end), tuple(m.facing_target_xy), m) for m, end in zip(facing, ends)
                 if m.facing_mode == 'TARGET' and m.facing_target_xy is not None and end > m.distance_m)


def track_xy_at(track, times_s):
    """(K, 2) positions of a track ((T,) seconds, (T, 2) metres) at times_s (K,), linear
    between its samples and held before the first and after the last."""
    times, xy = track
    t = np.asarray(times_s, dtype=np.float64)
    return np.stack([np.interp(t, times, xy[:, 0]), np.interp(t, times, xy[:, 1])], axis=-1)


def track_of(mark):
    """The mark's facing target track as ((T,) seconds, (T, 2) metres), or None."""
    if not mark.facing_target_track:
        return None
    a = np.asarray(mark.facing_target_track, dtype=np.float64).reshape(-1, 3)
    return a[:, 0], a[:, 1:]


def toward(points_xy, target_xy, fallback):
    """Unit directions (K, 2) from points (K, 2) to target (2,); `fallback` (K, 2) at the target."""
    d = np.asarray(target_xy, dtype=np.float64) - np.asarray(points_xy, dtype=np.float64)
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    return np.where(n > 1e-6, d / np.maximum(n, 1e-12), fallback)


def target_facing_errors_deg(path_s, positions_xy, headings, segments, fps=None):
    """[(mark, mean |facing error| in degrees)] over the frames whose progress path_s (T,)
    lies in each target segment (positions (T, 2), headings (T,) radians); fps: the
    frames' rate (a moving target's track is read at frame / fps seconds; None: where
    the target is at Frame Start)."""
    out = []
    path_s = np.asarray(path_s)
    for lo, hi, xy, mark in segments:
        inside = (path_s >= lo) & (path_s < hi)
        if not np.any(inside):
            continue
        track = track_of(mark)
        goal = xy if track is None or fps is None else track_xy_at(track, np.flatnonzero(inside) / fps)
        d = np.asarray(goal) - np.asarray(positions_xy)[inside]
        error = np.arctan2(d[:, 1], d[:, 0]) - np.asarray(headings)[inside]
        out.append((mark, float(np.degrees(np.mean(np.abs((error + np.pi) % (2 * np.pi) - np.pi))))))
    return out


# --- one bake's directing -------------------------------------------------------------------

def directed(settings, facing, marks, path, match_path, origin_xy):
    """(MatchSettings, facing model) of a bake directed by `marks`.

    settings: core.matching.MatchSettings; facing: its facing model or None (the tangent).
    path: the schedule (scheduled_path) in world metres; match_path: the same as matched
    (scaled by 1/k about origin_xy (2,) for a rig at another size, else path itself)."""
    from dataclasses import replace
    from .matching import FacingModel
    k = match_path.length / path.length
    o = np.asarray(origin_xy, dtype=np.float64)
    segments = tuple((lo * k, hi * k, g) for lo, hi, g in gait_segments(marks, path.length))
    targets = tuple((lo * k, hi * k, tuple(o + (np.asarray(xy) - o) * k), scaled_track(track_of(mark), o, k))
                    for lo, hi, xy, mark in target_segments(marks, path.length))
    settings = replace(settings, follow_clock=follows_clock(marks), end_facing_rad=end_facing_rad(path, marks),
                       tag_segments=tuple((lo, hi, gait_tag(g)) for lo, hi, g in segments),
                       correction_segments=tuple((lo, hi, TARGET_CORRECTION_FACTOR) for lo, hi, _, _ in targets))
    # the holds on the world schedule: the same clock as match_path's, and the mark
    # distances and target positions are world metres (facing angles do not scale)
    windows, turns = hold_facings(path, marks), facing_turns(segments)
    if windows or turns or targets:
        facing = MarkFacing(facing or FacingModel(), windows, turns, targets)
    return settings, facing


def scaled_track(track, origin_xy, k):
    """A track ((T,), (T, 2)) scaled by k about origin_xy (2,) (capture space), or None."""
    if track is None:
        return None
    times, xy = track
    return times, origin_xy + (xy - origin_xy) * k
