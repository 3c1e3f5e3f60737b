"""The scene's ground as a height field: heights and normals on a regular grid under the
path's footprint, sampled once (bridge/ground.py raycasts the meshes), looked up
bilinearly at any ground point, so that the per-frame cost is a few numpy operations.

World metres, z up. The grid covers [origin_x, origin_x + (nx - 1) cell_m] x
[origin_y, origin_y + (ny - 1) cell_m]; outside it, and where no face was hit (missing),
the ground is flat at fallback_z (the flat bake's floor) with normal +z.
"""

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .errors import MotionMatchingError

CELL_M = 0.05               # grid spacing: a 0.15 m kerb becomes a 5 cm ramp, a 0.28 m tread 5 cells
MARGIN_M = 1.0              # the grid reaches this far beyond the path (the body strays off it, legs reach)
MAX_CELLS = 250_000         # a longer footprint gets coarser cells (the sampling stays under a second)


class GroundError(MotionMatchingError):
    pass


@dataclass(frozen=True)
class GridSpec:
    """Where a height field is sampled: origin_xy (2,) of cell (0, 0), cell_m, shape (ny, nx)."""
    origin_xy: np.ndarray
    cell_m: float
    shape: tuple

    def points_xy(self):
        """(ny * nx, 2) ground points of the cells, row-major (y rows, x columns)."""
        ny, nx = self.shape
        x = self.origin_xy[0] + self.cell_m * np.arange(nx)
        y = self.origin_xy[1] + self.cell_m * np.arange(ny)
        gx, gy = np.meshgrid(x, y)
        return np.stack([gx.ravel(), gy.ravel()], axis=1)


def dense_polyline(points_xy, step_m):
    """(M, 2) the polyline through ground points (N, 2) with points at most step_m apart."""
    p = np.asarray(points_xy, np.float64).reshape(-1, 2)
    if len(p) < 2:
        return p
    counts = np.maximum(np.ceil(np.linalg.norm(np.diff(p, axis=0), axis=1) / step_m).astype(int), 1)
    segment = np.repeat(np.arange(len(counts)), counts)
    u = (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)) / np.repeat(counts, counts)
    return np.vstack([p[segment] + (p[segment + 1] - p[segment]) * u[:, None], p[-1:]])


def near_cells(spec, points_xy, margin_m=MARGIN_M):
    """(ny * nx,) bool: the cells of `spec` within margin_m of any ground point (N, 2)
    (the path's dense points): only those are sampled (a curved path's bounding box is
    mostly far from it)."""
    distance, _ = cKDTree(dense_polyline(points_xy, spec.cell_m)).query(spec.points_xy(), k=1)
    return distance <= margin_m + spec.cell_m


def footprint_grid(points_xy, margin_m=MARGIN_M, cell_m=CELL_M, max_cells=MAX_CELLS):
    """GridSpec over the bounding box of ground points (N, 2) plus margin_m, cells of
    cell_m metres, coarser where more than max_cells would be needed."""
    p = np.asarray(points_xy, np.float64).reshape(-1, 2)
    lo, hi = p.min(axis=0) - margin_m, p.max(axis=0) + margin_m
    area = float(np.prod(hi - lo))
    cell = max(cell_m, float(np.sqrt(area / max_cells)))
    nx, ny = (np.ceil((hi - lo) / cell).astype(int) + 1)
    return GridSpec(lo, cell, (int(ny), int(nx)))


class HeightField:
    """Ground heights (ny, nx) and unit normals (ny, nx, 3) on `spec`'s grid; `missing`
    (ny, nx) bool marks cells with no face under them (their height is fallback_z)."""

    def __init__(self, spec, heights, normals, fallback_z=0.0):
        self.spec = spec
        heights = np.asarray(heights, np.float64).reshape(spec.shape)
        normals = np.asarray(normals, np.float64).reshape(spec.shape + (3,))
        self.missing = ~np.isfinite(heights)
        self.fallback_z = float(fallback_z)
        self.heights = np.where(self.missing, self.fallback_z, heights)
        up = normals[..., 2:3] < 0.0            # a face seen from below: its normal turned up
        normals = np.where(up, -normals, normals)
        normals[self.missing] = (0.0, 0.0, 1.0)
        self.normals = normals / np.maximum(np.linalg.norm(normals, axis=-1, keepdims=True), 1e-12)

    def _cells(self, xy):
        """Bilinear corners and weights of ground points xy (..., 2): (i0, j0, i1, j1, wy, wx,
        inside) with i rows (y) and j columns (x); inside False off the grid."""
        xy = np.asarray(xy, np.float64)
        ny, nx = self.spec.shape
        u = (xy - self.spec.origin_xy) / self.spec.cell_m
        inside = (u[..., 0] >= 0.0) & (u[..., 0] <= nx - 1) & (u[..., 1] >= 0.0) & (u[..., 1] <= ny - 1)
        ux, uy = np.clip(u[..., 0], 0.0, nx - 1), np.clip(u[..., 1], 0.0, ny - 1)
        j0 = np.minimum(np.floor(ux).astype(int), max(nx - 2, 0))
        i0 = np.minimum(np.floor(uy).astype(int), max(ny - 2, 0))
        j1, i1 = np.minimum(j0 + 1, nx - 1), np.minimum(i0 + 1, ny - 1)
        return i0, j0, i1, j1, (uy - i0)[..., None], (ux - j0)[..., None], inside

    def _bilinear(self, grid, xy):
        i0, j0, i1, j1, wy, wx, inside = self._cells(xy)
        g = grid.reshape(grid.shape[:2] + (-1,))
        value = (g[i0, j0] * (1 - wx) + g[i0, j1] * wx) * (1 - wy) + (g[i1, j0] * (1 - wx) + g[i1, j1] * wx) * wy
        return value, inside

    def heights_at(self, xy):
        """Ground heights (...) in metres at ground points xy (..., 2)."""
        value, inside = self._bilinear(self.heights, xy)
        return np.where(inside, value[..., 0], self.fallback_z)

    def normals_at(self, xy):
        """Unit ground normals (..., 3) at ground points xy (..., 2)."""
        value, inside = self._bilinear(self.normals, xy)
        value = np.where(inside[..., None], value, (0.0, 0.0, 1.0))
        return value / np.maximum(np.linalg.norm(value, axis=-1, keepdims=True), 1e-12)

    def missing_at(self, xy):
        """(...) bool: no face under ground points xy (..., 2) (nearest cell; off the grid too)."""
        i0, j0, i1, j1, wy, wx, inside = self._cells(xy)
        i = np.where(wy[..., 0] < 0.5, i0, i1)
        j = np.where(wx[..., 0] < 0.5, j0, j1)
        return ~inside | self.missing[i, j]


class ScaledGround:
    """A ground seen in a space scaled by 1/scale about the ground point origin_xy (and z = 0):
    a rig at object scale k matched and posed at the capture's size (core.retarget.
    about_start). Heights and normals as a HeightField's."""

    def __init__(self, field, origin_xy, scale):
        self.field, self.origin_xy, self.scale = field, np.asarray(origin_xy, np.float64), float(scale)

    def _world(self, xy):
        return self.origin_xy + (np.asarray(xy, np.float64) - self.origin_xy) * self.scale

    def heights_at(self, xy):
        return self.field.heights_at(self._world(xy)) / self.scale

    def normals_at(self, xy):
        return self.field.normals_at(self._world(xy))

    def missing_at(self, xy):
        return self.field.missing_at(self._world(xy))


def scaled_about(field, origin_xy, scale):
    """`field` in the space scaled by 1/scale about origin_xy (ScaledGround); itself at scale 1."""
    return field if field is None or abs(scale - 1.0) < 1e-12 else ScaledGround(field, origin_xy, scale)


def missing_stretches(field, path_xy, arclength_m):
    """[(from_m, to_m)] along a path (points (N, 2) at arclength_m (N,)) where the ground
    has no faces under it."""
    missing = field.missing_at(path_xy)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], missing.astype(int), [0]])))
    return [(float(arclength_m[a]), float(arclength_m[b - 1])) for a, b in edges.reshape(-1, 2)]
