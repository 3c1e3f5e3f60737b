"""Quaternions as numpy arrays (..., 4) in (w, x, y, z) order, Blender's convention.

All functions broadcast over leading axes. Rotation matrices are (..., 3, 3) and act on
column vectors (v' = R @ v).
"""

import numpy as np


def normalize(q, eps=1e-12):
    return q / np.maximum(np.linalg.norm(q, axis=-1, keepdims=True), eps)


def identity(shape=()):
    q = np.zeros(tuple(shape) + (4,))
    q[..., 0] = 1.0
    return q


def inv(q):
    """Conjugate (the inverse of a unit quaternion)."""
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _components(*values):
    """(..., len(values)) array of same-shaped component arrays; one allocation, no stack
    (the database build calls these per bone and per clip: call overhead dominates)."""
    out = np.empty(values[0].shape + (len(values),), dtype=values[0].dtype)
    for k, v in enumerate(values):
        out[..., k] = v
    return out


def mul(a, b):
    """Hamilton product a * b (apply b first, then a)."""
    a, b = np.asarray(a), np.asarray(b)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return _components(
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _cross(a, b):
    """a x b over the last axis (3): np.cross's arithmetic (and type promotion) without its axis handling."""
    dtype = np.promote_types(a.dtype, b.dtype)
    a, b = a.astype(dtype, copy=False), b.astype(dtype, copy=False)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return _components(a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0)


def mul_vec(q, v):
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4)."""
    q, v = np.asarray(q), np.asarray(v)
    qv = q[..., 1:]
    t = 2.0 * _cross(qv, v)
    return v + q[..., :1] * t + _cross(qv, t)


def abs(q):
    """The same rotation with w >= 0 (shortest-path representative)."""
    return np.where(q[..., :1] < 0.0, -q, q)


def unroll(q, axis=0):
    """Flip signs along `axis` so consecutive quaternions lie in the same hemisphere."""
    q = np.array(q, copy=True)
    q = np.moveaxis(q, axis, 0)
    for i in range(1, len(q)):
        flip = np.sum(q[i] * q[i - 1], axis=-1) < 0.0
        q[i][flip] = -q[i][flip]
    return np.moveaxis(q, 0, axis)


def from_axis_angle(axis, angle):
    axis = np.asarray(axis, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)
    half = 0.5 * angle[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * axis], axis=-1)


def from_angle_z(angle):
    """Rotation about the vertical (Z) axis by `angle` radians."""
    angle = np.asarray(angle, dtype=np.float64)
    q = np.zeros(angle.shape + (4,))
    q[..., 0] = np.cos(0.5 * angle)
    q[..., 3] = np.sin(0.5 * angle)
    return q


def to_scaled_angle_axis(q, eps=1e-8):
    """Rotation vector (..., 3): axis * angle in radians (q taken on the short path)."""
    q = abs(q)
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    scale = np.where(s > eps, angle / np.maximum(s, eps), 2.0)
    return q[..., 1:] * scale


def from_scaled_angle_axis(v, eps=1e-8):
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    half = 0.5 * angle
    scale = np.where(angle > eps, np.sin(half) / np.maximum(angle, eps), 0.5)
    return np.concatenate([np.cos(half), v * scale], axis=-1)


def to_matrix(q):
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], axis=-2)


def from_matrix(m):
    """Unit quaternions from rotation matrices (..., 3, 3) (robust branch selection)."""
    m = np.asarray(m, dtype=np.float64)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    trace = m00 + m11 + m22
    candidates = np.stack([
        np.stack([1 + trace, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
        np.stack([m[..., 2, 1] - m[..., 1, 2], 1 + m00 - m11 - m22, m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]], -1),
        np.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0], 1 - m00 + m11 - m22, m[..., 1, 2] + m[..., 2, 1]], -1),
        np.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], 1 - m00 - m11 + m22], -1),
    ], axis=-2)
    best = np.argmax(np.stack([trace, m00, m11, m22], -1), axis=-1)
    q = np.take_along_axis(candidates, best[..., None, None], axis=-2)[..., 0, :]
    return abs(normalize(q))


_AXES = {"X": 0, "Y": 1, "Z": 2}


def from_euler(angles, order="XYZ"):
    """Blender Euler angles (..., 3) = (x, y, z) radians, rotation mode `order` (e.g. 'ZXY').

    Blender's order names the axis applied first: 'XYZ' is R = Rz @ Ry @ Rx.
    """
    angles = np.asarray(angles, dtype=np.float64)
    q = identity(angles.shape[:-1])
    for axis_name in order:
        i = _AXES[axis_name]
        unit = np.zeros(3)
        unit[i] = 1.0
        q = mul(from_axis_angle(unit, angles[..., i]), q)
    return q


def to_euler(q, order="XYZ"):
    """Blender Euler angles (..., 3) (x, y, z radians) for rotation mode `order`.

    Inverse of from_euler; the middle angle lies in [-pi/2, pi/2].
    """
    m = to_matrix(q)
    i, j, k = (_AXES[a] for a in order)  # applied first, second, third: R = Rk Rj Ri
    # Parity of the permutation decides the signs.
    sign = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    # For R = Rk(c) Rj(b) Ri(a): R[k, i] = -sign * sin(b)
    sin_b = np.clip(-sign * m[..., k, i], -1.0, 1.0)
    b = np.arcsin(sin_b)
    a = np.arctan2(sign * m[..., k, j], m[..., k, k])
    c = np.arctan2(sign * m[..., j, i], m[..., i, i])
    # Gimbal lock: cos(b) ~ 0, put the whole rotation into a.
    locked = np.abs(sin_b) > 1.0 - 1e-9
    if np.any(locked):
        a_locked = np.arctan2(-sign * m[..., j, k], m[..., j, j])
        a = np.where(locked, a_locked, a)
        c = np.where(locked, 0.0, c)
    out = np.empty(m.shape[:-2] + (3,))
    out[..., i], out[..., j], out[..., k] = a, b, c
    return out


def slerp(a, b, t):
    """Spherical interpolation from a to b (..., 4) by t, on the short path.

    t is a scalar, (...,) or (..., 1), broadcasting against the quaternions' leading axes.
    """
    t = np.asarray(t, dtype=np.float64)
    if t.ndim and t.shape[-1] != 1:
        t = t[..., None]
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0.0, -b, b)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.sin(theta)
    small = sin_theta < 1e-6
    wa = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / np.where(small, 1.0, sin_theta))
    wb = np.where(small, t, np.sin(t * theta) / np.where(small, 1.0, sin_theta))
    return normalize(wa * a + wb * b)


def heading(q):
    """Heading angle (radians about Z) of the rotated +X axis, projected on the ground."""
    fwd = mul_vec(q, np.array([1.0, 0.0, 0.0]))
    return np.arctan2(fwd[..., 1], fwd[..., 0])
