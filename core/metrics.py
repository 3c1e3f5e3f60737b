"""Quality figures of a baked motion, from world joint positions.

Foot sliding is the MANN paper's height-weighted measure: per toe and frame,
v * (2 - 2^(h / H)) where h < H, v the toe's horizontal speed (m/s), h its height (m).
"""

import numpy as np

from . import features as feat
from .sampling import moving_average

SLIDE_HEIGHT_M = 0.025


def segment_distance(points, a, b):
    """(T,) distance of each point (T, 2) to its segment a (T, 2) -> b (T, 2)."""
    ab = b - a
    u = np.clip(np.einsum("ij,ij->i", points - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12),
                0.0, 1.0)
    return np.linalg.norm(points - (a + u[:, None] * ab), axis=-1)


def split_segments(polyline, max_length_m):
    """Segment ends a, b (M, 2) of a polyline (N, 2) with every segment cut into equal
    pieces no longer than max_length_m: the same curve, in pieces of bounded size."""
    a, b = polyline[:-1], polyline[1:]
    pieces = np.maximum(np.ceil(np.linalg.norm(b - a, axis=-1) / max_length_m), 1).astype(int)
    owner = np.repeat(np.arange(len(a)), pieces)
    first = np.repeat(np.cumsum(pieces) - pieces, pieces)
    k = np.arange(len(owner)) - first
    step = (b - a)[owner] / pieces[owner, None]
    return a[owner] + k[:, None] * step, a[owner] + (k + 1)[:, None] * step


class PolylineDistance:
    """Exact distance to a polyline (N, 2) through a k-d tree (scipy.spatial.cKDTree) of
    its segments' midpoints, the segments cut into pieces of at most `max_length_m`
    (default: the median segment length). A segment whose midpoint is at r from a point
    is at least r - h from it (h its half length): the nearest midpoints give an upper
    bound d, and only the pieces with midpoints within d + h_max need an exact look.
    Per query point the cost is logarithmic in the path's size, not linear."""

    NEIGHBOURS = 8

    def __init__(self, polyline, max_length_m=None):
        from scipy.spatial import cKDTree
        polyline = np.asarray(polyline, dtype=np.float64)[:, :2]
        if len(polyline) == 1:
            polyline = np.r_[polyline, polyline]
        lengths = np.linalg.norm(np.diff(polyline, axis=0), axis=-1)
        if max_length_m is None:
            max_length_m = float(np.median(lengths))
        extent = float(np.ptp(polyline, axis=0).max()) if len(polyline) else 0.0
        # At most ~16 pieces per original segment on average: a polyline of a few long
        # segments among many short ones stays small.
        max_length_m = max(max_length_m, extent / (16.0 * len(lengths)), 1e-9)
        self.a, self.b = split_segments(polyline, max_length_m)
        self.half_m = 0.5 * float(np.max(np.linalg.norm(self.b - self.a, axis=-1)))
        self.tree = cKDTree(0.5 * (self.a + self.b))

    def __call__(self, points):
        """(T,) distance of each point (T, 2) to the polyline."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if len(points) == 0:
            return np.zeros(0)
        k = min(self.NEIGHBOURS, len(self.a))
        r, idx = self.tree.query(points, k=k)
        r, idx = r.reshape(len(points), k), idx.reshape(len(points), k)
        d = segment_distance(np.repeat(points, k, axis=0), self.a[idx.ravel()], self.b[idx.ravel()])
        best = d.reshape(len(points), k).min(axis=1)
        # A piece not among the k nearest midpoints is at least r_k - h away: exact when
        # that is no less than the best found, else look at every piece that could be.
        unsure = np.flatnonzero((r[:, -1] - self.half_m < best) & (k < len(self.a)))
        if len(unsure):
            near = self.tree.query_ball_point(points[unsure], best[unsure] + self.half_m)
            counts = np.array([len(n) for n in near])
            pieces = np.concatenate([np.asarray(n, dtype=np.intp) for n in near])
            d = segment_distance(np.repeat(points[unsure], counts, axis=0), self.a[pieces], self.b[pieces])
            # (every ball holds at least the piece that gave `best`)
            best[unsure] = np.minimum(best[unsure], np.minimum.reduceat(d, np.r_[0, np.cumsum(counts)[:-1]]))
        return best


def distance_to_polyline(points, polyline):
    """(T,) distance of each point (T, 2) to a polyline (N, 2) (PolylineDistance)."""
    return PolylineDistance(polyline)(points)


def distance_to_polyline_brute(points, polyline):
    """(T,) distance_to_polyline by looking at every segment for every point (O(T N), for tests)."""
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    denom = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
    best = np.full(len(points), np.inf)
    for start in range(0, len(points), 256):  # chunks keep the (chunk, N) arrays small
        p = points[start:start + 256, None, :]
        u = np.clip(np.einsum("tij,ij->ti", p - a, ab) / denom, 0.0, 1.0)
        closest = a + u[..., None] * ab
        best[start:start + 256] = np.min(np.linalg.norm(p - closest, axis=-1), axis=1)
    return best


def foot_sliding(toe_positions, fps, height_m=SLIDE_HEIGHT_M, floor_z=0.0):
    """Mean height-weighted toe sliding (m/s) for toe positions (T, K, 3)."""
    speed = np.linalg.norm(feat.velocity(toe_positions[..., :2], fps), axis=-1)
    h = toe_positions[..., 2] - floor_z
    weight = np.where(h < height_m, 2.0 - np.power(2.0, np.clip(h, None, height_m) / height_m), 0.0)
    return float(np.mean(speed * weight))


def max_joint_acceleration(positions, hips_index, fps):
    """Largest acceleration (m/s^2) of any joint relative to the hips, positions (T, B, 3)."""
    if len(positions) < 3:
        return 0.0
    rel = positions - positions[:, hips_index:hips_index + 1]
    acc = (rel[2:] - 2 * rel[1:-1] + rel[:-2]) * fps * fps
    return float(np.max(np.linalg.norm(acc, axis=-1)))


def facing_error_deg(heading, tangents):
    """(T,) absolute angle (degrees) between body heading (T,) and path tangents (T, 2)."""
    want = np.arctan2(tangents[:, 1], tangents[:, 0])
    return np.degrees(np.abs(feat.wrap_angle(heading - want)))


def smoothed_speed(positions_xy, fps, window_s=1.0):
    """(T,) ground speed (m/s) of positions (T, 2) metres at fps, averaged over a centred
    window of window_s seconds (a stride's speed, not a step's)."""
    speed_m_s = np.linalg.norm(feat.velocity(positions_xy, fps), axis=-1)
    return moving_average(speed_m_s, round(window_s * fps))


def bake_metrics(path, hips, toes, positions, hips_index, heading, transitions, fps, skip_s=1.0,
                 progress=None):
    """Quality figures (dict) of a bake.

    path: core.path.Path; hips (T, 3), toes (T, 2, 3), positions (T, B, 3) world; heading (T,)
    body facing; transitions: number of jumps. Path and facing errors skip the first skip_s.
    progress: (T,) arc length reached per frame (the simulation's), else found from the hips.
    """
    count = len(hips)
    skip = min(int(round(skip_s * fps)), max(count - 1, 0))
    error = distance_to_polyline(hips[:, :2], path.points)
    # Progress per frame for tangents and desired speed: nearest point, searched forward.
    if progress is None:
        from .path import nearest_forward
        s, progress = 0.0, np.empty(count)
        for t in range(count):
            s = nearest_forward(path, hips[t, :2], s, 2.0)
            progress[t] = s
    tangents = path.tangent_at(progress)
    speed = smoothed_speed(hips[:, :2], fps)
    moving = progress < path.length - 0.75
    moving[:skip] = False
    desired = path.speed_at(progress)
    duration = (count - 1) / fps if count > 1 else 0.0
    return {
        "frames": int(count),
        "duration_s": float(duration),
        "path_error_mean_m": float(np.mean(error[skip:])) if count > skip else 0.0,
        "path_error_max_m": float(np.max(error[skip:])) if count > skip else 0.0,
        "end_distance_m": float(np.linalg.norm(hips[-1, :2] - path.points[-1])) if count else 0.0,
        "speed_mean_m_s": float(np.mean(speed[moving])) if np.any(moving) else 0.0,
        "desired_speed_mean_m_s": float(np.mean(desired[moving])) if np.any(moving) else 0.0,
        "foot_sliding_m_s": foot_sliding(toes, fps),
        "max_joint_acceleration_m_s2": max_joint_acceleration(positions, hips_index, fps),
        "facing_error_mean_deg": float(np.mean(facing_error_deg(heading, tangents)[moving])) if np.any(moving) else 0.0,
        "transitions_per_s": float(transitions / duration) if duration > 0 else 0.0,
    }


def keyed_figures(path, sim, keyed, hips_index, toe_tips, scale, skip_s=1.0, facing_fell_back=""):
    """bake_metrics of a bake as keyed, plus how its simulation ended: `keyed` the
    core.output.BakedMotion the action holds (world metres, the scene's frame rate),
    measured against the drawn `path` (path errors after skip_s) at its hips (index
    hips_index) and toe tips (T, 2, 3); `sim` the core.matching.Simulation (at the
    database rate, matched at the capture's size: `scale` turns its progress into the
    drawn path's metres); facing_fell_back: the marks baked facing the path instead."""
    # The simulation's progress and heading at the keyed frames (the database rate -> the scene's).
    frames = np.arange(len(keyed.rotations)) * sim.fps / keyed.fps
    steps = np.arange(len(sim.rows))
    progress = np.interp(frames, steps, np.asarray(sim.path_s)) * scale
    heading = np.interp(frames, steps, np.unwrap(np.asarray(sim.root_heading)))
    figures = bake_metrics(path, keyed.world_positions[:, hips_index], toe_tips, keyed.world_positions, hips_index,
                           heading, len(sim.transitions), keyed.fps, skip_s=skip_s, progress=progress)
    figures["arrived"] = bool(sim.arrived)
    figures["capped"] = bool(sim.capped)
    figures["end_reason"] = sim.end_reason
    figures["max_duration_s"] = float(sim.max_duration_s)
    figures["stall_recoveries"] = int(sim.stall_recoveries)
    figures["facing_fell_back"] = facing_fell_back
    figures["frames"] = len(sim.rows)
    return figures
