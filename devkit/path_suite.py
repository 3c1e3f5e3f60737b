"""The bake issue's suite of drawn paths, in the character's frame.

Each path is (points (N, 2) metres, times (N,) seconds of drawing) in a frame where the
character stands at the origin facing +X; `place` moves it to a rig's start.
"""

import numpy as np

SPACING_M = 0.05


def _timed(points, speed):
    """Drawing times (N,) for points (N, 2) drawn at speed (N,) or scalar m/s."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    speed = np.broadcast_to(np.asarray(speed, dtype=np.float64), (len(points),))
    mid = 0.5 * (speed[1:] + speed[:-1])
    return np.concatenate([[0.0], np.cumsum(seg / mid)])


def _polyline(corners, spacing=SPACING_M):
    corners = np.asarray(corners, dtype=np.float64)
    out = [corners[0]]
    for a, b in zip(corners[:-1], corners[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
        t = np.linspace(0, 1, n + 1)[1:, None]
        out.extend(a + (b - a) * t)
    return np.array(out)


def straight(length_m=12.0, speed=1.4):
    p = _polyline([[0, 0], [length_m, 0]])
    return p, _timed(p, speed)


def circle(radius_m=2.5, laps=1.0, speed=1.4):
    """Counter-clockwise circle starting at the origin heading +X (centre at (0, r))."""
    n = int(2 * np.pi * radius_m * laps / SPACING_M)
    a = np.linspace(0, 2 * np.pi * laps, n + 1)
    p = np.stack([radius_m * np.sin(a), radius_m * (1 - np.cos(a))], axis=1)
    return p, _timed(p, speed)


def s_curve(length_m=14.0, amplitude_m=2.0, speed=1.4):
    x = np.linspace(0, length_m, int(length_m / SPACING_M) + 1)
    y = amplitude_m * np.sin(2 * np.pi * x / length_m)
    p = np.stack([x, y], axis=1)
    return p, _timed(p, speed)


def zigzag(segment_m=3.0, corners=4, speed=1.4):
    """90-degree corners, alternating left and right."""
    pts, heading, pos = [[0.0, 0.0]], 0.0, np.zeros(2)
    for k in range(corners + 1):
        pos = pos + segment_m * np.array([np.cos(heading), np.sin(heading)])
        pts.append(pos.copy())
        heading += np.pi / 2 if k % 2 == 0 else -np.pi / 2
    p = _polyline(pts)
    return p, _timed(p, speed)


def figure8(lobe_m=3.0, speed=1.4):
    """A self-crossing figure-8 (Gerono lemniscate) drawn from its crossing, heading +X+Y."""
    n = int(8 * lobe_m / SPACING_M)
    t = np.linspace(0, 2 * np.pi, n + 1)
    x = 2 * lobe_m * np.sin(t)
    y = lobe_m * np.sin(t) * np.cos(t) * 2
    p = np.stack([x, y], axis=1)
    # rotate so the start tangent is +X
    d = p[1] - p[0]
    a = -np.arctan2(d[1], d[0])
    r = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    p = p @ r.T
    return p, _timed(p, speed)


def off_path(offset_m=2.0, length_m=12.0, speed=1.4):
    """A straight walk whose path starts 2 m to the character's left."""
    p = _polyline([[0, offset_m], [length_m, offset_m]])
    return p, _timed(p, speed)


def slow_then_fast(length_m=16.0, slow=1.0, fast=2.6):
    p = _polyline([[0, 0], [length_m, 0]])
    speed = np.where(p[:, 0] < length_m / 2, slow, fast)
    return p, _timed(p, speed)


def paused(pause_s=2.0, before_m=5.0, after_m=5.0, speed=1.4, still_points=20):
    """A straight walk drawn at `speed` whose pen stands still for pause_s seconds after
    before_m metres (still_points points at that place, timed through the pause), then
    draws on for after_m metres."""
    before = _polyline([[0, 0], [before_m, 0]])
    after = _polyline([[before_m, 0], [before_m + after_m, 0]])[1:]
    t_before = _timed(before, speed)
    t_still = t_before[-1] + np.linspace(0.0, pause_s, still_points + 1)[1:]
    t_after = t_still[-1] + _timed(np.r_[before[-1:], after], speed)[1:]
    points = np.r_[before, np.repeat(before[-1:], still_points, axis=0), after]
    return points, np.r_[t_before, t_still, t_after]


SUITE = {
    "straight_walk": lambda: straight(12.0, 1.4),
    "circle_r4": lambda: circle(4.0, 1.0, 1.4),
    "circle_r2.5": lambda: circle(2.5, 1.0, 1.3),
    "s_curve": s_curve,
    "zigzag": zigzag,
    "figure8": figure8,
    "run_20m": lambda: straight(20.0, 3.5),
    "off_path_start": off_path,
    "slow_then_fast": slow_then_fast,
}


def place(points, position, heading):
    """Points (N, 2) from the character's frame to world, start at `position` facing `heading`."""
    c, s = np.cos(heading), np.sin(heading)
    return points @ np.array([[c, s], [-s, c]]) + np.asarray(position)[:2]


def random_corner_path(rng, corners=5, speed_range=(1.1, 1.8)):
    """A walk of straight 2-4 m segments joined by sharp corners of 45-120 degrees either
    way, drawn at a constant speed from speed_range (m/s); rng: numpy Generator."""
    pts, heading, pos = [[0.0, 0.0]], 0.0, np.zeros(2)
    for _ in range(corners):
        pos = pos + rng.uniform(2.0, 4.0) * np.array([np.cos(heading), np.sin(heading)])
        pts.append(pos.copy())
        heading += rng.choice([-1.0, 1.0]) * np.radians(rng.uniform(45.0, 120.0))
    p = _polyline(pts)
    return p, _timed(p, rng.uniform(*speed_range))


def random_smooth_path(rng, speed_range=(1.0, 1.8)):
    """A 12-20 m walk whose curvature is a sum of three random sinusoids (radii down to
    about 1 m), straight for its first metre, drawn at a constant speed (m/s)."""
    length = rng.uniform(12.0, 20.0)
    s = np.arange(0.0, length, SPACING_M)
    curvature = sum(rng.uniform(-0.35, 0.35) * np.sin(2 * np.pi * s / rng.uniform(3.0, 10.0) + rng.uniform(0, 6))
                    for _ in range(3))
    curvature[:20] = 0.0
    heading = np.cumsum(curvature) * SPACING_M
    p = np.cumsum(np.stack([np.cos(heading), np.sin(heading)], axis=-1) * SPACING_M, axis=0)
    p -= p[0]
    return p, _timed(p, rng.uniform(*speed_range))


def random_paths(count, seed=7):
    """{name: (points, times)}: `count` corner paths ('corner00', ...) and `count` smooth
    ones ('smooth00', ...), the same for the same seed."""
    rng = np.random.default_rng(seed)
    out = {}
    for i in range(count):
        out[f"corner{i:02d}"] = random_corner_path(rng)
        out[f"smooth{i:02d}"] = random_smooth_path(rng)
    return out


# --- issue 17's harder paths (shot review); not in SUITE's regression limits ----------

def hairpin(leg_m=5.0, radius_m=0.6, speed=1.3):
    """Out 5 m, a 180-degree turn of 0.6 m radius to the left, and back."""
    out = _polyline([[0, 0], [leg_m, 0]])
    a = np.linspace(-np.pi / 2, np.pi / 2, int(np.pi * radius_m / SPACING_M) + 1)[1:]
    turn = np.stack([leg_m + radius_m * np.cos(a), radius_m + radius_m * np.sin(a)], axis=1)
    back = _polyline([[leg_m, 2 * radius_m], [0, 2 * radius_m]])[1:]
    p = np.concatenate([out, turn, back])
    return p, _timed(p, speed)


def meander(length_m=80.0, amplitude_m=3.0, wavelength_m=16.0, speed=1.4):
    """An 80 m walk winding left and right."""
    x = np.linspace(0, length_m, int(length_m / SPACING_M) + 1)
    y = amplitude_m * np.sin(2 * np.pi * x / wavelength_m)
    p = np.stack([x, y], axis=1)
    return p, _timed(p, speed)


def stop_and_go(first_m=5.0, second_m=5.0, pause_s=2.0, speed=1.3):
    """Walk 5 m, stand for a drawn 2 s pause (the pen held still), walk 5 m on."""
    p = _polyline([[0, 0], [first_m + second_m, 0]])
    times = _timed(p, speed)
    times[p[:, 0] > first_m + 1e-9] += pause_s
    return p, times


HARD = {
    "hairpin": hairpin,
    "run_s_curve": lambda: s_curve(20.0, 2.5, 3.5),
    "meander_80m": meander,
    "stop_and_go": stop_and_go,
    "straight_30s": lambda: straight(42.0, 1.4),
}

# Every path the shot review measures (benchmarks/run_all.py, tests/blender/test_shot_review.py).
SHOT_REVIEW = {**SUITE, **HARD}
