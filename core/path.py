"""The drawn path: a ground polyline parameterised by arc length, with a speed profile.

Points arrive in drawing order as world positions (N, 3); heights are dropped (the path
lives on the ground plane z = 0, metres). The polyline is cleaned of hand jitter with a
small Gaussian in arc length (corners survive to about a centimetre), resampled at a
uniform spacing, and given a desired speed at every sample: either how fast the user
drew (the paper's third condition: close points = slow mouse = slow character) or a
constant. Where the pen stood still while drawing (a pause), the path's clock stands: the
pause is a hold of that many seconds at its point (`pauses`), tapered into and out of as a
stop, and the bake follows the path by its clock there as at a hold mark (core.marks).
"""

from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import cumulative_trapezoid

from . import defaults
from .errors import MotionMatchingError
from .sampling import gaussian_smooth

MIN_LENGTH_M = 0.5             # shorter paths cannot hold a single step cycle
ARRIVAL_DECEL_M_S2 = 1.5   # comfortable deceleration when arriving at the end (m/s^2)
STOP_SPEED_M_S = 0.05          # the desired speed at a stop (the arrival taper's floor)
START_SPEED_M_S = 0.6          # the desired speed leaving a stop (the first step's)
PAUSE_SPEED_FRACTION = 0.2     # the pen slower than this fraction of the stroke's median drawing speed is still
PAUSE_MIN_S = 0.3              # a stillness at least this long is a pause (the clock stands there)
PAUSE_END_M = 0.1              # a pause this close to an end is before the walk or after it: not a hold
MIN_STEP_M = 0.005             # points closer than this are mouse jitter, not shape
SMOOTH_SIGMA_M = 0.02          # Gaussian in arc length: removes jitter, keeps corners
SMOOTH_SPACING_M = 0.005       # fine grid the smoothing runs on
SPEED_WINDOW_M = 0.5           # drawn speed = distance / time over this much path
MAX_CLIMB_RATIO = 0.7          # ground length / 3D length below this: a vertical stroke
DEFAULT_SPACING_M = 0.05
DEFAULT_SPEED_LIMITS_M_S = (0.3, 3.8)   # what walking and running mocap covers


class PathError(MotionMatchingError):
    """A stroke or curve that cannot be followed; the message says how to fix it."""


@dataclass
class Path:
    """Ground path resampled at uniform arc length.

    points    (N, 2) ground XY, metres
    arclength (N,)   metres from the start, uniform step (spacing, rounded to divide length)
    speed     (N,)   desired speed, m/s
    timed     True when `speed` came from the drawing time
    length    total arc length, metres
    pauses    ((arc length m, seconds), ...) where the drawing paused: the path's clock
              stands there that long (a hold; `with_arrival` puts it into `speed`)
    """
    points: np.ndarray
    arclength: np.ndarray
    speed: np.ndarray
    timed: bool
    length: float
    pauses: tuple = ()
    tangents: np.ndarray = field(init=False, repr=False)      # (N, 2) unit
    travel_time: np.ndarray = field(init=False, repr=False)   # (N,) seconds from the start

    def __post_init__(self):
        self.tangents = _normalize(np.gradient(self.points, self.arclength, axis=0))
        self.travel_time = cumulative_travel_time(self.arclength, self.speed)
        # Built once: the bake looks positions and tangents up every frame.
        self._points_at = linear_in_arclength(self.arclength, self.points)
        self._tangents_at = linear_in_arclength(self.arclength, self.tangents)

    def position_at(self, s):
        """Ground position(s) (..., 2) at arc length(s) s (...,) metres, clamped to the path."""
        return self._points_at(np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length))

    def tangent_at(self, s):
        """Unit tangent(s) (..., 2) at arc length(s) s (...,) metres."""
        return _normalize(self._tangents_at(np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)))

    def speed_at(self, s):
        """Desired speed (...,) m/s at arc length(s) s (...,) metres."""
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        return np.interp(s, self.arclength, self.speed)

    def time_at(self, s):
        """Seconds (...,) to travel from the start to arc length(s) s at the desired speed."""
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        return np.interp(s, self.arclength, self.travel_time)

    def arclength_after(self, s_now, dt_s):
        """Arc length (...,) reached dt_s (...,) seconds after s_now, following the speed
        profile exactly (piecewise-linear pace); stops at the end of the path."""
        t = self.time_at(s_now) + np.asarray(dt_s, dtype=np.float64)
        return np.interp(t, self.travel_time, self.arclength)


def path_from_points(points_world, times_s=None, speed_mode=defaults.SPEED_MODE, constant_speed=defaults.SPEED_M_S,
                     speed_limits=DEFAULT_SPEED_LIMITS_M_S, drawn_speed_scale=defaults.DRAWN_SPEED_SCALE,
                     spacing=DEFAULT_SPACING_M):
    """Build a Path from drawn points.

    points_world      (N, 3) (or (N, 2)) world positions in drawing order, metres
    times_s           (N,) drawing time of each point, seconds, non-decreasing, or None
    speed_mode        'DRAWN' (speed from times_s) or 'CONSTANT'
    constant_speed    m/s for CONSTANT, and for DRAWN without usable timing
    speed_limits      (min, max) m/s the drawn speed is clamped to
    drawn_speed_scale multiplier from drawing speed to character speed
    spacing           arc-length spacing of the resampled path, metres
    """
    points, times = _validated(points_world, times_s)
    ground = points[:, :2]

    s_raw = polyline_arclength(ground)
    keep = jitter_mask(s_raw)
    ground, s_raw = ground[keep], s_raw[keep]
    times = None if times is None else times[keep]

    s_raw_fine = uniform_arclength(s_raw[-1], SMOOTH_SPACING_M)
    # Point-reflected ends: the stroke starts and ends where it was drawn.
    fine = gaussian_smooth(resample(ground, s_raw, s_raw_fine), SMOOTH_SIGMA_M / SMOOTH_SPACING_M, ends="fixed")
    s_fine = polyline_arclength(fine)
    length = float(s_fine[-1])
    arclength = uniform_arclength(length, spacing)
    points_out = resample(fine, s_fine, arclength)

    timed = speed_mode == 'DRAWN' and times is not None and times[-1] > times[0]
    pauses = ()
    if timed:
        # The pauses leave the drawing speed (their time is a hold, not a slow stretch).
        raw_pauses, times = drawn_pauses(s_raw, times)
        # smoothing shortens the jittery raw polyline a little: map back sample by sample
        s_drawn = np.interp(arclength, s_fine, s_raw_fine)
        drawn_time = np.interp(s_drawn, s_raw, _fill_untimed(s_raw, times))
        speed = drawn_speed(arclength, drawn_time, SPEED_WINDOW_M)
        speed = np.clip(speed * drawn_speed_scale, *speed_limits)
        # at the nearest sample: the stop's taper and the hold (with_holds) are on samples
        at = [arclength[np.argmin(np.abs(arclength - np.interp(s, s_raw_fine, s_fine)))] for s, _ in raw_pauses]
        pauses = tuple((float(s), seconds) for s, (_, seconds) in zip(at, raw_pauses)
                       if PAUSE_END_M <= s <= length - PAUSE_END_M)
    else:
        speed = np.full(len(arclength), float(constant_speed))
    return Path(points=points_out, arclength=arclength, speed=speed, timed=bool(timed),
                length=length, pauses=pauses)


def drawn_pauses(arclength, times, fraction=PAUSE_SPEED_FRACTION, min_pause_s=PAUSE_MIN_S):
    """(pauses ((arc length m, seconds), ...), times (N,) without them) of a stroke drawn
    through points at `arclength` (N,) metres at `times` (N,) seconds: a pause is a run of
    segments drawn slower than `fraction` of the stroke's median drawing speed lasting at
    least min_pause_s, placed at the run's middle; it lasts its time less the time its
    length takes at the median speed. Its segments are left untimed in the returned
    times (their ends at one time: _fill_untimed gives them the drawing pace)."""
    ds, dt = np.diff(arclength), np.diff(times)
    timed = dt > 1e-6
    if not np.any(timed):
        return (), times
    speed = ds / np.maximum(dt, 1e-9)
    typical = float(np.median(speed[timed]))
    still = timed & (speed < fraction * typical)
    pauses = []
    edges = np.diff(np.r_[0, still.astype(np.int8), 0])
    for i, j in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
        seconds = float(dt[i:j].sum() - ds[i:j].sum() / max(typical, 1e-9))
        if seconds >= min_pause_s:
            pauses.append((0.5 * float(arclength[i] + arclength[j]), seconds))
            dt[i:j] = 0.0
    if not pauses:
        return (), times
    return tuple(pauses), np.r_[times[0], times[0] + np.cumsum(dt)]


def with_arrival(path, decel_m_s2=ARRIVAL_DECEL_M_S2):
    """A copy of `path` whose speed tapers to rest at the end, v <= sqrt(2 a (L - s)):
    the future the matcher asks for slows down in time to stop, as a person would,
    instead of arriving at full speed and overshooting. A path with pauses (drawn) also
    stops at each: it starts from rest, tapers into and out of every pause (stop_taper)
    and its clock stands there for the pause (with_holds)."""
    remaining = np.maximum(path.length - path.arclength, 0.0)
    speed = np.minimum(path.speed, np.sqrt(2.0 * decel_m_s2 * remaining) + STOP_SPEED_M_S)
    if path.pauses:
        stops = [0.0, path.length] + [s for s, _ in path.pauses]
        speed = with_holds(path.arclength, np.minimum(speed, stop_taper(path.arclength, stops, decel_m_s2)),
                           hold_samples(path, path.pauses))
    return Path(points=path.points, arclength=path.arclength, speed=speed, timed=path.timed,
                length=path.length, pauses=path.pauses)


def nearest_sample(path, distance_m):
    """Index of the path sample nearest to arc length distance_m."""
    return int(np.clip(np.round(distance_m / max(path.arclength[1] - path.arclength[0], 1e-9)),
                       0, len(path.arclength) - 1))


def hold_samples(path, holds):
    """{sample index: seconds} of holds ((arc length m, seconds), ...) on `path`, the
    seconds of holds at one sample added."""
    out = {}
    for distance_m, seconds in holds:
        i = nearest_sample(path, distance_m)
        out[i] = out.get(i, 0.0) + float(seconds)
    return out


def stop_taper(arclength, stops_m, accel_m_s2=ARRIVAL_DECEL_M_S2, floor_m_s=STOP_SPEED_M_S,
               start_m_s=START_SPEED_M_S):
    """(N,) the fastest speed from which the character can stop at the next stop ahead,
    sqrt(2 a d) + floor, and can have reached since the last stop behind, sqrt(v0^2 + 2 a d)
    (it starts at v0 = start_m_s: a start from standing takes no longer than its first
    step). stops_m: arc lengths (metres) of the start, the holds and the end.

    The last sample, where the path ends in a stop, gets a third of the speed of the one
    before: the trapezoidal pace (cumulative_travel_time) then gives the last interval the
    time of an even deceleration to rest, 2 ds / v, where the floor's pace would make it a
    slow creep (about half a second per 5 cm sample, a timing mark at the end met early)."""
    stops = np.sort(np.asarray(stops_m, dtype=np.float64))
    s = np.asarray(arclength, dtype=np.float64)
    ahead = stops[np.minimum(np.searchsorted(stops, s, side='right'), len(stops) - 1)]
    behind = stops[np.maximum(np.searchsorted(stops, s, side='right') - 1, 0)]
    stopping = np.sqrt(2.0 * accel_m_s2 * np.maximum(ahead - s, 0.0)) + floor_m_s
    starting = np.sqrt(start_m_s ** 2 + 2.0 * accel_m_s2 * np.maximum(s - behind, 0.0))
    taper = np.minimum(stopping, starting)
    if len(s) > 1 and s[-1] >= stops[-1] - 1e-9:
        taper[-1] = max(taper[-2] / 3.0, floor_m_s)
    return taper


def with_holds(arclength, speed, hold_index):
    """speed (N,) with the sample after each hold's sample slowed so that the travel time
    grows by exactly the hold there (the time is spent at the mark; the arrival time at the
    mark itself is unchanged). hold_index: sample index -> seconds."""
    speed = speed.copy()
    ds = float(arclength[1] - arclength[0]) if len(arclength) > 1 else 0.0
    for i, hold_s in hold_index.items():
        j = min(i + 1, len(speed) - 1)
        if j == i or ds <= 0.0:
            continue
        # the two trapezoid intervals around sample j carry ds/v_j between them
        speed[j] = 1.0 / (hold_s / ds + 1.0 / speed[j])
    return speed


def cruise_speed_range(path, decel_m_s2=ARRIVAL_DECEL_M_S2):
    """(slowest, fastest) desired speed in m/s before the arrival taper of `with_arrival`
    begins (the speeds the path asks for while travelling)."""
    stop_m = float(np.max(path.speed)) ** 2 / (2.0 * decel_m_s2)
    cruise = path.speed[path.arclength <= path.length - stop_m]
    cruise = cruise if len(cruise) else path.speed
    return float(cruise.min()), float(cruise.max())


def nearest_forward(path, position_xy, s_last, window_m=2.0):
    """Arc length (metres) of the path point nearest to position_xy (2,), searched only in
    [s_last, s_last + window_m]: progress never goes back and never jumps to a later
    branch of a self-crossing path (loop, figure-8) that is outside the window."""
    s_lo = float(np.clip(s_last, 0.0, path.length))
    s_hi = min(s_lo + window_m, path.length)
    i0 = max(np.searchsorted(path.arclength, s_lo, side='right') - 1, 0)
    i1 = min(np.searchsorted(path.arclength, s_hi, side='left'), len(path.arclength) - 1)
    i0 = min(i0, len(path.arclength) - 2)   # at the very end, keep the last segment
    i1 = max(i1, i0 + 1)
    a, b = path.points[i0:i1], path.points[i0 + 1:i1 + 1]
    sa, sb = path.arclength[i0:i1], path.arclength[i0 + 1:i1 + 1]
    ab = b - a
    p = np.asarray(position_xy, dtype=np.float64)[:2]
    u = np.clip(np.einsum('ij,ij->i', p - a, ab) / np.maximum(np.einsum('ij,ij->i', ab, ab), 1e-12),
                0.0, 1.0)
    s = np.clip(sa + u * (sb - sa), s_lo, s_hi)
    d = np.linalg.norm(path.position_at(s) - p, axis=-1)
    return float(s[np.argmin(d)])


# --- pieces ------------------------------------------------------------------------

def polyline_arclength(points):
    """Cumulative length (N,) metres of a polyline (N, D)."""
    return np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=-1))]


def jitter_mask(arclength, min_step_m=MIN_STEP_M):
    """Keep the first point of every min_step_m of arc length, and the last point."""
    bins = np.floor(arclength / min_step_m)
    keep = np.r_[True, np.diff(bins) > 0]
    keep[-1] = True
    return keep


def uniform_arclength(length_m, spacing_m):
    """Arc lengths (M,) from 0 to length_m with a uniform step as close to spacing_m as
    divides the length."""
    return np.linspace(0.0, length_m, max(int(round(length_m / spacing_m)), 1) + 1)


def linear_in_arclength(arclength, values):
    """The piecewise-linear function of arc length through values (N, D) at `arclength`
    (N,) metres, non-decreasing (PiecewiseLinear): called with arc lengths s (...) inside
    [arclength[0], arclength[-1]], it returns (..., D). A repeated arc length (a
    zero-length segment, no shape) keeps its first value."""
    arclength = np.asarray(arclength, dtype=np.float64)
    keep = np.r_[True, np.diff(arclength) > 0]
    return PiecewiseLinear(arclength[keep], np.asarray(values, dtype=np.float64)[keep])


class PiecewiseLinear:
    """Linear interpolation through values (N, D) at increasing knots x (N,), linear
    extrapolation outside (as scipy's degree-1 BSpline). The segment is found by bisection
    (np.searchsorted): the bake evaluates it every frame, and a BSpline's evaluation walks
    its knots linearly from the first, a cost that grows with the path."""

    def __init__(self, x, values):
        self.x = np.asarray(x, dtype=np.float64)
        self.values = np.asarray(values, dtype=np.float64)
        if len(self.x) == 1:                        # a single knot: constant
            self.x = np.r_[self.x, self.x + 1.0]
            self.values = np.concatenate([self.values, self.values])
        self.slopes = np.diff(self.values, axis=0) / np.diff(self.x)[:, None]

    def __call__(self, s):
        s = np.asarray(s, dtype=np.float64)
        last = len(self.x) - 2
        if s.ndim == 0:                              # the common call: one arc length, kept cheap
            x = float(s)
            i = min(max(int(self.x.searchsorted(x, side='right')) - 1, 0), last)
            return self.values[i] + (x - self.x[i]) * self.slopes[i]
        i = np.clip(self.x.searchsorted(s, side='right') - 1, 0, last)
        return self.values[i] + (s - self.x[i])[..., None] * self.slopes[i]


def resample(points, arclength, s):
    """Polyline (N, D) with cumulative `arclength` (N,) metres at arc lengths s (M,) metres
    inside it: (M, D)."""
    return linear_in_arclength(arclength, points)(s)


def drawn_speed(arclength, time_s, window_m=SPEED_WINDOW_M):
    """Drawing speed (N,) m/s = distance / time over a window of arc length centred on each
    sample (one-sided at the ends). Mouse timestamps jitter by milliseconds; a secant over
    half a metre averages that away while still following a slow-then-fast stroke."""
    lo = np.clip(arclength - 0.5 * window_m, 0.0, arclength[-1])
    hi = np.clip(arclength + 0.5 * window_m, 0.0, arclength[-1])
    dt = np.interp(hi, arclength, time_s) - np.interp(lo, arclength, time_s)
    return (hi - lo) / np.maximum(dt, 1e-6)


def cumulative_travel_time(arclength, speed):
    """Seconds (N,) from the start to each sample moving at `speed` (N,) m/s: the integral
    of the pace 1/speed, trapezoidal (exact for piecewise-linear pace)."""
    pace_s_per_m = 1.0 / np.maximum(speed, 1e-6)
    return cumulative_trapezoid(pace_s_per_m, arclength, initial=0.0)


def _fill_untimed(arclength, times):
    """Times made strictly increasing: segments with no time (the jump between two joined
    strokes, repeated timestamps) are given the stroke's mean drawing pace, so a join is
    neither a sprint nor a stop."""
    ds, dt = np.diff(arclength), np.diff(times)
    timed = dt > 1e-6
    pace_s_per_m = dt[timed].sum() / max(ds[timed].sum(), 1e-9)
    dt = np.where(timed, dt, ds * pace_s_per_m)
    return np.r_[0.0, np.cumsum(dt)]


def _normalize(v, eps=1e-12):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), eps)


def _validated(points_world, times_s):
    """(points (N, 3), times (N,) or None) after the checks that give PathError."""
    points = np.asarray(points_world, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise PathError(f"Path points must be an (N, 3) array, got shape {points.shape}")
    if points.shape[1] == 2:
        points = np.c_[points, np.zeros(len(points))]
    if len(points) == 0:
        raise PathError("The path has no points: draw a stroke on the ground first")
    if not np.all(np.isfinite(points)):
        bad = int(np.count_nonzero(~np.all(np.isfinite(points), axis=1)))
        raise PathError(f"The path has {bad} point(s) with NaN or infinite coordinates: "
                        "fix or redraw the stroke")
    if len(points) < 2:
        raise PathError("The path is a single point: draw a stroke, not a dot")

    length_3d = polyline_arclength(points)[-1]
    extent = np.linalg.norm(points - points[0], axis=-1).max()
    if extent < MIN_STEP_M:
        raise PathError(f"All {len(points)} points of the path are at the same place: "
                        "draw a stroke that moves across the ground")
    length_ground = polyline_arclength(points[:, :2])[-1]
    if length_ground < MAX_CLIMB_RATIO * length_3d:
        raise PathError(
            f"The stroke was drawn in a vertical plane: it travels {length_ground:.2f} m on "
            f"the ground for {length_3d:.2f} m drawn. Draw it from the top view, or set the "
            "drawing plane to Top (XY) / stroke placement on the surface")
    if length_ground < MIN_LENGTH_M:
        raise PathError(f"The path is {length_ground:.2f} m long; it must be at least "
                        f"{MIN_LENGTH_M} m: draw a longer stroke")

    if times_s is None:
        return points, None
    times = np.asarray(times_s, dtype=np.float64).ravel()
    if times.shape != (len(points),):
        raise PathError(f"Got {times.size} drawing times for {len(points)} points")
    if not np.all(np.isfinite(times)):
        raise PathError("The drawing times contain NaN or infinite values")
    return points, times


# --- where a bake may start on a path, and for how many frames ---------------------------

# Blender's frame limits (MAXFRAME, MINAFRAME): keys beyond them collapse.
MAX_FRAME = 1048574
MIN_FRAME = -1048574


def check_start_on_path(path, position, max_start_distance_m, progress_window_m):
    """PathError when a character at `position` (2,) m cannot start along `path` (world):
    farther than max_start_distance_m from where its progress starts (the path's nearest
    point within its first max(progress_window_m, 3) m, as core.matching starts), or with
    less than MIN_LENGTH_M of the path ahead of that point."""
    window = max(progress_window_m, 3.0)
    s0 = nearest_forward(path, position, 0.0, window)
    start_m = float(np.linalg.norm(path.position_at(s0) - position))
    if start_m > max_start_distance_m:
        s_any = nearest_forward(path, position, 0.0, path.length)
        near_m = float(np.linalg.norm(path.position_at(s_any) - position))
        where = "" if near_m > max_start_distance_m - 1e-6 else (
            f" (it stands {near_m:.2f} m from a later part, {path.length - s_any:.2f} m before the path's end; "
            f"the walk begins at the path's start)")
        raise PathError(f"The character is {start_m:.2f} m from the path's start{where}, farther than "
                        f"{max_start_distance_m:g} m: move the character or the path")
    remaining_m = path.length - s0
    s_any = nearest_forward(path, position, 0.0, path.length)
    if np.linalg.norm(path.position_at(s_any) - position) + MIN_LENGTH_M < start_m:
        # Nearer to a later part than to the start (a path ending just behind the
        # character): what lies ahead of the character is what is left after that part.
        remaining_m = min(remaining_m, path.length - s_any)
    if remaining_m < MIN_LENGTH_M:
        raise PathError(f"Only {remaining_m:.2f} m of the path lies ahead of the character's nearest point on it "
                        f"(at least {MIN_LENGTH_M:g} m): the path ends at or behind the character. Draw it from "
                        f"the character forward, or move the character to the path's start")


def check_frame_range(frame_start, max_duration_s, scene_fps):
    """PathError when the keys of a bake starting at frame_start and lasting up to
    max_duration_s at scene_fps would leave Blender's frame range (MIN_FRAME, MAX_FRAME)."""
    last = frame_start + int(np.ceil(max_duration_s * scene_fps))
    if not MIN_FRAME <= frame_start <= MAX_FRAME:
        raise PathError(f"Frame Start {frame_start} is outside Blender's frame range ({MIN_FRAME} to {MAX_FRAME}): "
                        f"set a Frame Start inside it")
    if last > MAX_FRAME:
        raise PathError(f"Frame Start {frame_start}: a bake of up to {max_duration_s:.0f} s (Max Length) at "
                        f"{scene_fps:g} fps would key frames up to {last}, past Blender's last frame {MAX_FRAME}: "
                        f"lower Frame Start or Max Length")
