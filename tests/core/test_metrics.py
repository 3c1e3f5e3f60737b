"""core.metrics: the indexed distance to a polyline against looking at every segment."""


import numpy as np
import pytest

from core import metrics


def random_polyline(rng, n, kind):
    if kind == "walk":          # a winding walk at about 5 cm spacing
        heading = np.cumsum(rng.normal(0.0, 0.2, n))
        steps = 0.05 * np.stack([np.cos(heading), np.sin(heading)], axis=1)
        return np.cumsum(np.r_[np.zeros((1, 2)), steps], axis=0)
    if kind == "mixed":         # very long and very short segments, repeated points
        p = rng.uniform(-20, 20, (n, 2))
        p[::7] = p[np.maximum(np.arange(0, n, 7) - 1, 0)]
        return p
    return rng.uniform(-5, 5, (n, 2))          # "scatter": crossing segments everywhere


@pytest.mark.parametrize("kind", ["walk", "mixed", "scatter"])
@pytest.mark.parametrize("seed", range(4))
def test_indexed_distance_matches_brute_force(kind, seed):
    rng = np.random.default_rng(seed)
    line = random_polyline(rng, int(rng.integers(2, 400)), kind)
    centre, size = line.mean(axis=0), np.ptp(line, axis=0).max() + 1.0
    near = line[rng.integers(0, len(line), 300)] + rng.normal(0.0, 0.2, (300, 2))
    far = centre + rng.uniform(-3 * size, 3 * size, (300, 2))
    points = np.r_[near, far, line[:5], [centre + [1e4, -3e3]]]
    np.testing.assert_allclose(metrics.distance_to_polyline(points, line),
                               metrics.distance_to_polyline_brute(points, line), rtol=0, atol=1e-9)


def test_degenerate_polylines():
    p = np.array([[0.0, 0.0], [3.0, 4.0]])
    assert metrics.distance_to_polyline(p, np.array([[0.0, 0.0]]))[1] == pytest.approx(5.0)
    assert metrics.distance_to_polyline(p, np.zeros((3, 2)))[1] == pytest.approx(5.0)
    assert metrics.distance_to_polyline(np.zeros((0, 2)), p).shape == (0,)


def test_a_circle_around_the_point_is_exact():
    a = np.linspace(0, 2 * np.pi, 2000)
    circle = np.stack([np.cos(a), np.sin(a)], axis=1) * 10.0
    np.testing.assert_allclose(metrics.distance_to_polyline(np.zeros((1, 2)), circle),
                               metrics.distance_to_polyline_brute(np.zeros((1, 2)), circle), atol=1e-9)
