"""The query's future trajectory: where the character should be, and face, in 1/3, 2/3, 1 s.

Conventions for the whole project: Z up, ground = XY plane, metres, seconds; headings and
root-local coordinates as in core.features (to_local, to_world).

The paper's re-connection (PAPER.md, "Turning a drawn path into the query's future
trajectory"): traj_mouse is the path from the nearest point on, timed by the path's speed
profile; traj_translated is the same shifted to start at the character. A cosine ramp
w(tau) = 0.5 cos(pi tau / RANGE) + 0.5 (tau <= RANGE, then 0) blends them,

    t(tau) = w(tau) traj_translated(tau) + (1 - w(tau)) traj_mouse(tau)
           = traj_mouse(tau) + w(tau) offset,     offset = character - path(s_now)

so t(0) is the character and t(RANGE) is on the path. (The paper prints the roles of the
two curves swapped; this is the intent.) Facing is the unit tangent of t (the TANGENT
heuristic); the pace network replaces `Future.directions` through the same structure.
"""

from dataclasses import dataclass

import numpy as np

from .features import FUTURE_TIMES_S

MIN_MOTION_M_S = 1e-6      # slower than this the trajectory has no tangent of its own
STANDING_PATH_M_S = 0.2    # on a clock, a path slower than this stands (a hold): the facing is its own


@dataclass
class Future:
    """A future trajectory sampled at K times.

    times_s    (K,)   seconds ahead of now
    positions  (K, 2) world ground positions, metres
    directions (K, 2) world unit facing directions
    path_s     (K,)   arc length reached on the path, metres
    arrived    True when the future reaches the end of the path
    """
    times_s: np.ndarray
    positions: np.ndarray
    directions: np.ndarray
    path_s: np.ndarray
    arrived: bool


def future_trajectory(path, s_now, position_xy, times_s=FUTURE_TIMES_S, mode='BLEND', blend_range_s=1.0,
                      on_clock=False):
    """Future trajectory of a character at position_xy (2,) whose progress on `path` is
    s_now metres (from path.nearest_forward, or on_clock: where the path's clock is, which
    the character may be ahead of or behind), at times_s (K,) seconds ahead.

    mode 'BLEND': the paper's cosine re-connection over blend_range_s seconds.
    mode 'DIRECT': a straight line to the nearest path point at the path's speed, then the
    path (the paper's Fig. 3 comparison; it has a corner where it meets the path).
    The speed profile is integrated exactly (piecewise-linear pace), so there is no time
    step; `dense_future` samples a grid. Past the end of the path positions stop at the
    end and keep the last facing.
    """
    tau = np.asarray(times_s, dtype=np.float64).ravel()
    position_xy = np.asarray(position_xy, dtype=np.float64)[:2]
    if mode == 'BLEND':
        positions, velocities, s = blend_future(path, s_now, position_xy, tau, blend_range_s)
    elif mode == 'DIRECT':
        positions, velocities, s = direct_future(path, s_now, position_xy, tau)
    else:
        raise ValueError(f"Unknown trajectory mode {mode!r}: use 'BLEND' or 'DIRECT'")
    tangents = path.tangent_at(s)
    # Where the blend's velocity goes against the path (a character ahead of the path's
    # clock, as a little past a hold's mark: the pull back outweighs the path's own slow
    # motion), and on a clock where the path stands (a hold: its pull is then all there
    # is of the velocity), the future keeps the facing it had (or the path's): the
    # character waits, it does not turn round to walk back.
    along = np.sum(velocities * tangents, axis=-1)
    moving = (s < path.length - 1e-9) & (along >= -MIN_MOTION_M_S)
    if on_clock:
        moving &= path.speed_at(s) >= STANDING_PATH_M_S
    directions = facing_from_velocity(velocities, moving, tangents)
    arrived = bool(np.max(s, initial=s_now) >= path.length - 1e-9)
    return Future(times_s=tau, positions=positions, directions=directions, path_s=s,
                  arrived=arrived)


def dense_future(path, s_now, position_xy, horizon_s=1.0, dt=1.0 / 30.0, mode='BLEND',
                 blend_range_s=1.0):
    """future_trajectory on the grid 0, dt, 2 dt, ..., horizon_s (for plots and for
    measuring turning rates)."""
    tau = np.arange(int(round(horizon_s / dt)) + 1) * dt
    return future_trajectory(path, s_now, position_xy, tau, mode, blend_range_s)


def cosine_ramp(tau_s, range_s):
    """w(tau) = 0.5 cos(pi tau / range) + 0.5 for tau <= range, else 0; and dw/dtau (1/s)."""
    x = np.clip(np.asarray(tau_s, dtype=np.float64) / range_s, 0.0, 1.0)
    w = 0.5 * np.cos(np.pi * x) + 0.5
    dw = np.where(x < 1.0, -0.5 * np.pi / range_s * np.sin(np.pi * x), 0.0)
    return w, dw


def path_motion(path, s_now, tau_s):
    """Arc length (K,), position (K, 2) and velocity (K, 2) m/s of traj_mouse, the path
    from s_now travelled at the path's speed; velocity is zero once the end is reached."""
    s = path.arclength_after(s_now, tau_s)
    moving = (s < path.length - 1e-9)[:, None]
    velocity = np.where(moving, path.tangent_at(s) * path.speed_at(s)[:, None], 0.0)
    return s, path.position_at(s), velocity


def blend_future(path, s_now, position_xy, tau_s, range_s):
    """Positions (K, 2), velocities (K, 2) and path arc lengths (K,) of the cosine blend."""
    s, mouse, mouse_velocity = path_motion(path, s_now, tau_s)
    offset = position_xy - path.position_at(s_now)
    w, dw = cosine_ramp(tau_s, range_s)
    return mouse + w[:, None] * offset, mouse_velocity + dw[:, None] * offset, s


def direct_future(path, s_now, position_xy, tau_s):
    """Positions, velocities and path arc lengths of 'head straight for the nearest path
    point at the path's speed, then follow the path'."""
    target = path.position_at(s_now)
    gap = target - position_xy
    gap_m = float(np.linalg.norm(gap))
    approach_s = gap_m / max(float(path.speed_at(s_now)), 1e-6)
    on_path = tau_s >= approach_s
    s, mouse, mouse_velocity = path_motion(path, s_now, np.maximum(tau_s - approach_s, 0.0))
    x = np.clip(tau_s / max(approach_s, 1e-9), 0.0, 1.0)[:, None]
    heading_in = gap / max(approach_s, 1e-9)
    positions = np.where(on_path[:, None], mouse, position_xy + x * gap)
    velocities = np.where(on_path[:, None], mouse_velocity, heading_in)
    return positions, velocities, s


def facing_from_velocity(velocities, moving, fallback):
    """Unit facing (K, 2): the direction of the velocity (K, 2) while `moving` (K,) along
    the path; once stopped at the end (arrival), the last facing it had while moving, so
    that the query asks for a stop rather than a sidestep; `fallback` (K, 2) where it
    never moved (already at the end)."""
    speed = np.linalg.norm(velocities, axis=-1)
    moving = np.asarray(moving) & (speed > MIN_MOTION_M_S)
    facing = np.where(moving[:, None], velocities / np.maximum(speed, 1e-12)[:, None], fallback)
    last = np.maximum.accumulate(np.where(moving, np.arange(len(speed)), -1))
    return np.where((last >= 0)[:, None], facing[np.maximum(last, 0)], fallback)

