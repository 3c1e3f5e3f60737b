"""Steps too high to walk: a rise or a drop of the ground under the path, over a short
horizontal run, higher than a person steps up or down (a wall, a ledge, a cliff). The bake
stops before the first one (`stopped_before`) and says where it is.

Plain arrays: the height profile under the path at its sample spacing (core.ground's
HeightField.heights_at the path's points); world metres along the path (arc length).
"""

from dataclasses import dataclass

import numpy as np

from .path import ARRIVAL_DECEL_M_S2, MIN_LENGTH_M, STOP_SPEED_M_S, Path

MAX_STEP_HEIGHT_M = 0.20      # a rise or drop up to this is walked (a stair, a kerb); above it a wall or a cliff
STEP_RUN_M = 0.20             # over this horizontal run a rise is a step, not a slope (shorter than a tread,
                              # 0.25-0.30 m, so two risers are never summed; a 45 deg slope rises 0.20 in it)
STOP_BEFORE_STEP_M = 0.5      # the bake stops this far before the step (the toes, ahead of the hips, short of it)


@dataclass(frozen=True)
class Step:
    """A step too high to walk: at distance_m along the path (metres, its edge: the
    steepest sample of the rise), at ground point xy (2,), rising height_m (metres,
    negative: a drop)."""
    distance_m: float
    xy: tuple
    height_m: float

    def describe(self):
        """'a step of 0.45 m at 6.2 m along it (x 6.2, y 0.0)' (a drop: 'a drop of ...')."""
        kind = "step" if self.height_m > 0.0 else "drop"
        return (f"a {kind} of {abs(self.height_m):.2f} m at {self.distance_m:.1f} m along it "
                f"(x {self.xy[0]:.1f}, y {self.xy[1]:.1f})")


def first_step(arclength_m, heights_m, points_xy=None, blocked=None, max_step_m=MAX_STEP_HEIGHT_M,
               run_m=STEP_RUN_M):
    """The first Step too high to walk along a height profile, or None.

    arclength_m (N,) metres along the path, uniform spacing; heights_m (N,) the ground
    under the path there; points_xy (N, 2) the path's ground points (for Step.xy; default
    (s, 0)); blocked (N,) bool: samples not to judge (no face under them: walked flat
    there and warned about separately). A step: the height changes by more than
    max_step_m between two samples at most run_m apart."""
    s = np.asarray(arclength_m, np.float64)
    h = np.asarray(heights_m, np.float64)
    if len(s) < 2:
        return None
    ds = max(float(s[1] - s[0]), 1e-9)
    reach = max(int(np.floor(run_m / ds + 1e-9)), 1)
    skip = np.zeros(len(s), bool) if blocked is None else np.asarray(blocked, bool)
    first, rise = len(s), 0.0
    for k in range(1, min(reach, len(s) - 1) + 1):
        change = h[k:] - h[:-k]
        over = np.flatnonzero((np.abs(change) > max_step_m) & ~skip[k:] & ~skip[:-k])
        if len(over) and over[0] < first:
            first, rise = int(over[0]), float(change[over[0]])
    if first == len(s):
        return None
    # The edge: the steepest sample-to-sample change within the run that rises too high,
    # its height the whole change over the run (a riser spread over a grid cell or two).
    end = min(first + reach, len(s) - 1)
    window = np.abs(np.diff(h[first:end + 1]))
    edge = first + int(np.argmax(window))
    lo, hi = max(edge - reach, 0), min(edge + reach + 1, len(s))
    span = h[lo:hi]
    height = float(span.max() - span.min()) * (1.0 if rise > 0.0 else -1.0)
    at = 0.5 * (s[edge] + s[edge + 1])
    points = np.stack([s, np.zeros_like(s)], axis=1) if points_xy is None else np.asarray(points_xy, np.float64)
    xy = tuple(float(v) for v in 0.5 * (points[edge] + points[edge + 1]))
    return Step(float(at), xy, height)


def stop_distance_m(step, margin_m=STOP_BEFORE_STEP_M):
    """Metres along the path where a bake stops before `step`."""
    return step.distance_m - margin_m


def stopped_before(path, distance_m, decel_m_s2=ARRIVAL_DECEL_M_S2):
    """The core Path `path` up to distance_m along it (the samples at or before it), its
    speed tapered to rest at the new end as core.path.with_arrival tapers it (the speed
    before, holds and pauses included, kept), pauses past the end dropped; None when less
    than core.path.MIN_LENGTH_M would be left."""
    keep = int(np.searchsorted(path.arclength, distance_m, side='right'))
    if keep < 2 or path.arclength[keep - 1] < MIN_LENGTH_M:
        return None
    arclength = path.arclength[:keep]
    length = float(arclength[-1])
    speed = np.minimum(path.speed[:keep], np.sqrt(2.0 * decel_m_s2 * (length - arclength)) + STOP_SPEED_M_S)
    speed[-1] = max(speed[-2] / 3.0, STOP_SPEED_M_S)     # as core.path.stop_taper ends a path in a stop
    return Path(points=path.points[:keep], arclength=arclength, speed=speed, timed=path.timed, length=length,
                pauses=tuple((s, t) for s, t in path.pauses if s < length))


def marks_before(marks, distance_m):
    """The marks (core.marks.Mark) at or before distance_m along the path."""
    return tuple(m for m in marks if m.distance_m <= distance_m + 1e-9)

