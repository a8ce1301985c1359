"""Rotation maths: quaternions, matrices, axis-angle, continuous 6D and yaw about +y.

Conventions (docs/features.md):
- quaternions are (w, x, y, z), Hamilton product, rotating column vectors: v' = q v q*;
- matrices act on column vectors (v' = R @ v), shape (..., 3, 3);
- axis-angle is the rotation vector axis * angle (radians), shape (..., 3);
- continuous 6D (Zhou et al. 2019) is the first two COLUMNS of the matrix, (R[:, 0], R[:, 1]),
  shape (..., 6);
- yaw θ rotates about +y: forward (+z) goes to (sin θ, 0, cos θ), left (+x) to (cos θ, 0, -sin θ).

Every function is batched over leading axes, jit-able and differentiable (singular points are
guarded with the double-`where` trick so gradients stay finite). Functions are array-namespace
generic: numpy inputs run in numpy (float64 stays float64, used by the host feature path), jax
arrays and tracers run in jax.numpy.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

# Below this angle (rad) the small-angle series replace sin(x)/x-type ratios.
_SMALL_ANGLE = 1e-3


def array_namespace(*arrays):
    """jax.numpy if any input is a jax array or tracer, else numpy."""
    for a in arrays:
        if isinstance(a, jax.Array):
            return jnp
    return np


def _asarray(xp, x):
    return x if xp is jnp else np.asarray(x, dtype=np.result_type(np.asarray(x).dtype, np.float32))


def matmul(a, b):
    """a @ b for stacks of small matrices (..., n, k) x (..., k, m); elementwise under jax (XLA fuses
    it, where a dot per 3x3 product would compile and run slowly on CPU)."""
    xp = array_namespace(a, b)
    if xp is np:
        return np.matmul(a, b)
    return jnp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)


def matvec(m, v):
    """m @ v for (..., n, k) x (..., k) -> (..., n)."""
    xp = array_namespace(m, v)
    if xp is np:
        return np.matmul(m, np.asarray(v)[..., None])[..., 0]
    return jnp.sum(m * v[..., None, :], axis=-1)


def transpose(m):
    """Swap the last two axes (inverse of a rotation matrix)."""
    return array_namespace(m).swapaxes(m, -1, -2)


def _dot(a, b, xp):
    return xp.sum(a * b, axis=-1, keepdims=True)


def _cross(a, b, xp):
    return xp.cross(a, b)


def normalize(v, eps: float = 1e-12):
    """Unit vectors along the last axis; a zero vector stays zero (finite gradient). (..., n)."""
    xp = array_namespace(v)
    v = _asarray(xp, v)
    n2 = _dot(v, v, xp)
    ok = n2 > eps * eps
    return v / xp.sqrt(xp.where(ok, n2, 1.0)) * xp.where(ok, 1.0, 0.0)


def any_perpendicular(u):
    """A unit vector perpendicular to u (..., 3), chosen continuously away from the axes' poles."""
    xp = array_namespace(u)
    u = normalize(u)
    ex = xp.asarray([1.0, 0.0, 0.0], dtype=u.dtype)
    ey = xp.asarray([0.0, 1.0, 0.0], dtype=u.dtype)
    use_x = xp.abs(u[..., :1]) < 0.9
    return normalize(_cross(u, xp.where(use_x, ex, ey), xp))


def wrap_angle(a):
    """Angle wrapped to [-π, π) (radians), same shape."""
    xp = array_namespace(a)
    a = _asarray(xp, a)
    return (a + np.pi) % (2 * np.pi) - np.pi


# ---------------------------------------------------------------------------- quaternions


def quat_normalize(q):
    """Unit quaternions (..., 4)."""
    return normalize(q)


def quat_canonical(q):
    """The representative with w >= 0 (q and -q are the same rotation). (..., 4)."""
    xp = array_namespace(q)
    q = _asarray(xp, q)
    return xp.where(q[..., :1] < 0, -q, q)


def quat_multiply(a, b):
    """Hamilton product a ⊗ b (apply b, then a). (..., 4) x (..., 4) -> (..., 4)."""
    xp = array_namespace(a, b)
    a, b = _asarray(xp, a), _asarray(xp, b)
    aw, av = a[..., :1], a[..., 1:]
    bw, bv = b[..., :1], b[..., 1:]
    w = aw * bw - _dot(av, bv, xp)
    v = aw * bv + bw * av + _cross(av, bv, xp)
    return xp.concatenate([w, v], axis=-1)


def quat_conjugate(q):
    """(w, -x, -y, -z). (..., 4)."""
    xp = array_namespace(q)
    q = _asarray(xp, q)
    return xp.concatenate([q[..., :1], -q[..., 1:]], axis=-1)


def quat_inverse(q):
    """q⁻¹ = q* / |q|² (works for non-unit q). (..., 4)."""
    xp = array_namespace(q)
    q = _asarray(xp, q)
    return quat_conjugate(q) / _dot(q, q, xp)


def quat_rotate(q, v):
    """Rotate vectors v (..., 3) by quaternions q (..., 4) (normalised first)."""
    xp = array_namespace(q, v)
    q, v = quat_normalize(_asarray(xp, q)), _asarray(xp, v)
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * _cross(u, v, xp)
    return v + w * t + _cross(u, t, xp)


def quat_to_matrix(q):
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) (normalised first)."""
    xp = array_namespace(q)
    q = quat_normalize(_asarray(xp, q))
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return xp.stack([xp.stack(r, axis=-1) for r in rows], axis=-2)


def matrix_to_quat(m):
    """Unit quaternions (..., 4) with w >= 0 of rotation matrices (..., 3, 3).

    Shepperd's method: of the four algebraically equal formulas, each element uses the one with
    the largest pivot, so angles near π (w ≈ 0) are as accurate as angles near 0.
    """
    xp = array_namespace(m)
    m = _asarray(xp, m)
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    pivots = xp.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22,
                       1 - m00 + m11 - m22, 1 - m00 - m11 + m22], axis=-1)
    # Each candidate is 4·q·q_i for pivot i; dividing by its norm gives ±q.
    cands = xp.stack([
        xp.stack([pivots[..., 0], m21 - m12, m02 - m20, m10 - m01], axis=-1),
        xp.stack([m21 - m12, pivots[..., 1], m01 + m10, m02 + m20], axis=-1),
        xp.stack([m02 - m20, m01 + m10, pivots[..., 2], m12 + m21], axis=-1),
        xp.stack([m10 - m01, m02 + m20, m12 + m21, pivots[..., 3]], axis=-1),
    ], axis=-2)
    best = xp.argmax(pivots, axis=-1)
    onehot = (best[..., None] == xp.arange(4)).astype(m.dtype)
    q = xp.sum(cands * onehot[..., None], axis=-2)
    return quat_canonical(normalize(q))


def axis_angle_to_quat(aa):
    """Unit quaternions (..., 4) of rotation vectors (..., 3) (radians)."""
    xp = array_namespace(aa)
    aa = _asarray(xp, aa)
    a2 = _dot(aa, aa, xp)
    small = a2 < _SMALL_ANGLE**2
    angle = xp.sqrt(xp.where(small, 1.0, a2))
    # sin(θ/2)/θ, with its Taylor series near 0.
    k = xp.where(small, 0.5 - a2 / 48.0 + a2 * a2 / 3840.0, xp.sin(0.5 * angle) / angle)
    w = xp.where(small, 1.0 - a2 / 8.0 + a2 * a2 / 384.0, xp.cos(0.5 * angle))
    return xp.concatenate([w, aa * k], axis=-1)


def quat_to_axis_angle(q):
    """Rotation vectors (..., 3) with angle in [0, π] of quaternions (..., 4)."""
    xp = array_namespace(q)
    q = quat_canonical(quat_normalize(_asarray(xp, q)))
    w, v = q[..., :1], q[..., 1:]
    s2 = _dot(v, v, xp)
    small = s2 < (0.5 * _SMALL_ANGLE) ** 2
    s = xp.sqrt(xp.where(small, 1.0, s2))
    # θ / sin(θ/2) with θ = 2·atan2(s, w); near 0 it is 2/w·(1 + s²/(6w²)…) → use the series in s.
    k = xp.where(small, 2.0 + s2 / 3.0, 2.0 * xp.arctan2(s, w) / s)
    return v * k


def axis_angle_to_matrix(aa):
    """Rotation matrices (..., 3, 3) of rotation vectors (..., 3)."""
    return quat_to_matrix(axis_angle_to_quat(aa))


def matrix_to_axis_angle(m):
    """Rotation vectors (..., 3) with angle in [0, π] of rotation matrices (..., 3, 3)."""
    return quat_to_axis_angle(matrix_to_quat(m))


# ---------------------------------------------------------------------------- continuous 6D


def matrix_to_rot6d(m):
    """Continuous 6D: the first two columns (R[:, 0], R[:, 1]) concatenated. (..., 3, 3) -> (..., 6)."""
    xp = array_namespace(m)
    m = _asarray(xp, m)
    return xp.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


def rot6d_to_matrix(d6):
    """Rotation matrices (..., 3, 3) from 6D vectors (..., 6) by Gram-Schmidt.

    Columns are b1 = a1/|a1|, b2 = the part of a2 orthogonal to b1 (normalised), b3 = b1 × b2.
    When a2 is (nearly) parallel to a1, b2 falls back to a fixed perpendicular of b1.
    """
    xp = array_namespace(d6)
    d6 = _asarray(xp, d6)
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = normalize(a1)
    r = a2 - _dot(b1, a2, xp) * b1
    ok = _dot(r, r, xp) > (1e-6**2) * xp.maximum(_dot(a2, a2, xp), 1e-30)
    b2 = xp.where(ok, normalize(xp.where(ok, r, any_perpendicular(b1))), any_perpendicular(b1))
    b3 = _cross(b1, b2, xp)
    return xp.stack([b1, b2, b3], axis=-1)


# ---------------------------------------------------------------------------- two-vector rotations


def quat_between(u, v):
    """The minimal rotation (unit quaternion (..., 4)) taking direction u to direction v (..., 3).

    Antiparallel inputs rotate by π about a perpendicular of u.
    """
    xp = array_namespace(u, v)
    u, v = normalize(_asarray(xp, u)), normalize(_asarray(xp, v))
    c = _dot(u, v, xp)
    q = xp.concatenate([1.0 + c, _cross(u, v, xp)], axis=-1)
    opposite = (1.0 + c) < 1e-6
    flip = xp.concatenate([xp.zeros_like(c), any_perpendicular(u)], axis=-1)
    return normalize(xp.where(opposite, flip, q))


def matrix_between(u, v):
    """Matrix form of `quat_between` (..., 3, 3), by Rodrigues' formula (fewer ops than via quaternions).

    R = c·I + [w]x + w wᵀ/(1 + c) with w = u × v, c = u·v; antiparallel: R = 2 p pᵀ - I, p ⟂ u.
    """
    xp = array_namespace(u, v)
    u, v = normalize(_asarray(xp, u)), normalize(_asarray(xp, v))
    c = xp.sum(u * v, axis=-1)[..., None, None]
    w = _cross(u, v, xp)
    wx, wy, wz = w[..., 0], w[..., 1], w[..., 2]
    zero = xp.zeros_like(wx)
    skew = xp.stack([xp.stack([zero, -wz, wy], -1), xp.stack([wz, zero, -wx], -1),
                     xp.stack([-wy, wx, zero], -1)], -2)
    # 1 + c as |u + v|²/2: no cancellation when u and v are nearly opposite (1 + u·v loses digits
    # there, and w wᵀ/(1 + c) amplifies the loss into a non-orthogonal R).
    u_plus_v = u + v
    one_plus_c = 0.5 * xp.sum(u_plus_v * u_plus_v, axis=-1)[..., None, None]
    opposite = one_plus_c < 1e-6
    eye = xp.eye(3, dtype=u.dtype)
    near = c * eye + skew + w[..., :, None] * w[..., None, :] / xp.where(opposite, 1.0, one_plus_c)
    p = any_perpendicular(u)
    flip = 2.0 * p[..., :, None] * p[..., None, :] - eye
    return xp.where(opposite, flip, near)


def frame_from_two_vectors(a, b):
    """Orthonormal frame (..., 3, 3) with columns (x, y, z): x ∥ a, y in the plane of a and b.

    x = a/|a|, z = x × b normalised, y = z × x. A parallel b uses a perpendicular of a.
    """
    xp = array_namespace(a, b)
    a, b = _asarray(xp, a), _asarray(xp, b)
    ex = normalize(a)
    ez_raw = _cross(ex, b, xp)
    ok = _dot(ez_raw, ez_raw, xp) > 1e-12 * xp.maximum(_dot(b, b, xp), 1e-30)
    ez = xp.where(ok, normalize(xp.where(ok, ez_raw, any_perpendicular(ex))), any_perpendicular(ex))
    ey = _cross(ez, ex, xp)
    return xp.stack([ex, ey, ez], axis=-1)


# ---------------------------------------------------------------------------- yaw about +y


def yaw_to_matrix(yaw):
    """Rotation about +y by yaw (...,) radians -> (..., 3, 3): +z goes to (sin θ, 0, cos θ)."""
    xp = array_namespace(yaw)
    yaw = _asarray(xp, yaw)
    c, s = xp.cos(yaw), xp.sin(yaw)
    o, z = xp.ones_like(c), xp.zeros_like(c)
    return xp.stack([xp.stack([c, z, s], -1), xp.stack([z, o, z], -1), xp.stack([-s, z, c], -1)], -2)


def yaw_to_quat(yaw):
    """Quaternion (..., 4) of the rotation about +y by yaw (...,) radians."""
    xp = array_namespace(yaw)
    yaw = _asarray(xp, yaw)
    z = xp.zeros_like(yaw)
    return xp.stack([xp.cos(0.5 * yaw), z, xp.sin(0.5 * yaw), z], axis=-1)


def rotate_yaw(v, yaw):
    """Rotate 3-vectors v (..., 3) about +y by yaw (broadcast against v[..., 0])."""
    xp = array_namespace(v, yaw)
    v, yaw = _asarray(xp, v), _asarray(xp, yaw)
    c, s = xp.cos(yaw), xp.sin(yaw)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return xp.stack([c * x + s * z, xp.broadcast_to(y, (c * x).shape), -s * x + c * z], axis=-1)


def yaw_of_forward(forward):
    """Yaw θ = atan2(f_x, f_z) (...,) of forward vectors (..., 3) (the y component is ignored)."""
    xp = array_namespace(forward)
    forward = _asarray(xp, forward)
    return xp.arctan2(forward[..., 0], forward[..., 2])
