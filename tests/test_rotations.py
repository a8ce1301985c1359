"""Rotation maths against scipy.spatial.transform.Rotation (scipy quaternions are x, y, z, w)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from scemos_jax import rotations as R

N = 64
SEEDS = st.integers(0, 2**32 - 1)
FAST = settings(max_examples=15, deadline=None)


def scipy_wxyz(rot: Rotation) -> np.ndarray:
    return np.roll(rot.as_quat(), 1, axis=-1)


def canonical(q):
    q = np.asarray(q, np.float64)
    return np.where(q[..., :1] < 0, -q, q)


def assert_same_quat(a, b, atol):
    """q and -q are the same rotation (and near angle π float32 cannot tell which sign w has)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    err = np.minimum(np.abs(a - b).max(-1), np.abs(a + b).max(-1))
    assert err.max() < atol, err.max()


def random_rotations(seed, near=None):
    """N rotations; near='zero' or 'pi' puts the angles within 1e-6..1e-3 of the singular point."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=(N, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    if near == "zero":
        angle = 10.0 ** rng.uniform(-9, -3, size=(N, 1))
    elif near == "pi":
        angle = np.pi - 10.0 ** rng.uniform(-9, -3, size=(N, 1))
    else:
        angle = rng.uniform(0, np.pi, size=(N, 1))
    return Rotation.from_rotvec(axis * angle)


quat_to_matrix = jax.jit(R.quat_to_matrix)
matrix_to_quat = jax.jit(R.matrix_to_quat)
aa_to_matrix = jax.jit(R.axis_angle_to_matrix)
matrix_to_aa = jax.jit(R.matrix_to_axis_angle)
rot6d_to_matrix = jax.jit(R.rot6d_to_matrix)
quat_multiply = jax.jit(R.quat_multiply)
quat_rotate = jax.jit(R.quat_rotate)


@FAST
@given(SEEDS, st.sampled_from([None, "zero", "pi"]))
def test_quat_matrix_vs_scipy(seed, near):
    rot = random_rotations(seed, near)
    q = scipy_wxyz(rot)
    np.testing.assert_allclose(quat_to_matrix(jnp.asarray(q, jnp.float32)), rot.as_matrix(), atol=2e-6)
    q32 = matrix_to_quat(jnp.asarray(rot.as_matrix(), jnp.float32))
    assert (np.asarray(q32)[:, 0] >= 0).all()
    assert_same_quat(q32, q, 3e-6)
    # The numpy path is float64 and exact to rounding.
    np.testing.assert_allclose(R.matrix_to_quat(rot.as_matrix()), canonical(q), atol=1e-12)


@FAST
@given(SEEDS, st.sampled_from([None, "zero", "pi"]))
def test_axis_angle_vs_scipy(seed, near):
    rot = random_rotations(seed, near)
    aa = rot.as_rotvec()
    np.testing.assert_allclose(aa_to_matrix(jnp.asarray(aa, jnp.float32)), rot.as_matrix(), atol=2e-6)
    back = R.matrix_to_axis_angle(rot.as_matrix())
    # Near π, aa and -aa (angle π) are the same rotation: compare matrices there, vectors elsewhere.
    np.testing.assert_allclose(Rotation.from_rotvec(back).as_matrix(), rot.as_matrix(), atol=1e-12)
    if near != "pi":
        np.testing.assert_allclose(back, aa, atol=1e-12)
    back32 = np.asarray(matrix_to_aa(jnp.asarray(rot.as_matrix(), jnp.float32)), np.float64)
    np.testing.assert_allclose(Rotation.from_rotvec(back32).as_matrix(), rot.as_matrix(), atol=5e-6)


@FAST
@given(SEEDS)
def test_quaternion_algebra_vs_scipy(seed):
    a, b = random_rotations(seed), random_rotations(seed + 1)
    qa, qb = jnp.asarray(scipy_wxyz(a), jnp.float32), jnp.asarray(scipy_wxyz(b), jnp.float32)
    assert_same_quat(quat_multiply(qa, qb), scipy_wxyz(a * b), 2e-6)
    v = np.random.default_rng(seed).normal(size=(N, 3))
    np.testing.assert_allclose(quat_rotate(qa, jnp.asarray(v, jnp.float32)), a.apply(v), atol=2e-5)
    np.testing.assert_allclose(canonical(R.quat_inverse(scipy_wxyz(a))), canonical(scipy_wxyz(a.inv())), atol=1e-12)
    # Non-unit quaternions: the inverse still composes to the identity.
    q = scipy_wxyz(a) * 3.0
    np.testing.assert_allclose(R.quat_multiply(q, R.quat_inverse(q)), np.tile([1.0, 0, 0, 0], (N, 1)), atol=1e-12)


@FAST
@given(SEEDS)
def test_rot6d_round_trip_and_gram_schmidt(seed):
    rot = random_rotations(seed)
    m = rot.as_matrix()
    d6 = R.matrix_to_rot6d(m)
    np.testing.assert_array_equal(d6[:, :3], m[:, :, 0])  # first two COLUMNS
    np.testing.assert_array_equal(d6[:, 3:], m[:, :, 1])
    np.testing.assert_allclose(rot6d_to_matrix(jnp.asarray(d6, jnp.float32)), m, atol=2e-6)
    # A perturbed 6D vector maps to the float64 Gram-Schmidt reference.
    noisy = d6 + np.random.default_rng(seed).normal(scale=0.3, size=d6.shape)
    a1, a2 = noisy[:, :3], noisy[:, 3:]
    b1 = a1 / np.linalg.norm(a1, axis=-1, keepdims=True)
    b2 = a2 - np.sum(b1 * a2, -1, keepdims=True) * b1
    b2 /= np.linalg.norm(b2, axis=-1, keepdims=True)
    ref = np.stack([b1, b2, np.cross(b1, b2)], axis=-1)
    np.testing.assert_allclose(R.rot6d_to_matrix(noisy), ref, atol=1e-12)


def assert_rotation(m, atol):
    m = np.asarray(m, np.float64)
    eye = np.broadcast_to(np.eye(3), m.shape)
    np.testing.assert_allclose(np.swapaxes(m, -1, -2) @ m, eye, atol=atol)
    np.testing.assert_allclose(np.linalg.det(m), 1.0, atol=atol)


def test_rot6d_nearly_parallel_columns_give_a_rotation():
    a1 = np.array([[1.0, 0, 0], [0, 1, 0], [0.3, 0.4, 0.5], [0, 0, 2]])
    d6 = np.concatenate([a1, a1 * (1 + 1e-9) + 1e-12], axis=-1)
    for m in (R.rot6d_to_matrix(d6), rot6d_to_matrix(jnp.asarray(d6, jnp.float32))):
        assert np.isfinite(np.asarray(m)).all()
        assert_rotation(m, 2e-6)
        np.testing.assert_allclose(np.asarray(m)[:, :, 0], a1 / np.linalg.norm(a1, axis=-1, keepdims=True), atol=1e-6)


def _singular_gradients():
    zero = jnp.zeros(3)
    u = jnp.array([0.0, 1.0, 0.0])
    entry01 = jax.grad(lambda v: R.axis_angle_to_matrix(v)[0, 1])
    return [
        jax.grad(lambda v: R.axis_angle_to_matrix(v).sum())(zero),
        jax.grad(lambda q: R.quat_to_axis_angle(q).sum())(jnp.array([1.0, 0, 0, 0])),
        jax.grad(lambda v: R.normalize(v).sum())(zero),
        jax.grad(lambda d: R.rot6d_to_matrix(d).sum())(jnp.array([1.0, 0, 0, 1.0, 0, 0])),
        jax.grad(lambda v: R.matrix_between(u, v).sum())(-u),
        # Either side of the small-angle switch: the series is continuous with the exact formula.
        entry01(jnp.array([0.0, 0.0, 0.9e-3])), entry01(jnp.array([0.0, 0.0, 1.1e-3])),
    ]


def test_gradients_are_finite_at_singular_points():
    grads = jax.jit(_singular_gradients)()
    for g in grads:
        assert np.isfinite(np.asarray(g)).all()
    np.testing.assert_allclose(grads[-2], grads[-1], atol=1e-5)
    # d R[0,1] / d aa_z at aa = 0 is -1 (R ≈ I + [aa]x), a value that can fail.
    np.testing.assert_allclose(grads[-2][2], -1.0, atol=1e-5)


@FAST
@given(SEEDS)
def test_quat_between_maps_u_to_v(seed):
    rng = np.random.default_rng(seed)
    u, v = rng.normal(size=(N, 3)), rng.normal(size=(N, 3))
    v[:4] = -u[:4] * rng.uniform(0.5, 2, size=(4, 1))  # exactly antiparallel
    v[4:8] = u[4:8] * 2.0                               # parallel
    m = R.matrix_between(u, v)
    assert_rotation(m, 1e-12)
    un = u / np.linalg.norm(u, axis=-1, keepdims=True)
    vn = v / np.linalg.norm(v, axis=-1, keepdims=True)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", m, un), vn, atol=1e-12)
    # Minimal: the rotation angle equals the angle between u and v.
    angle = np.linalg.norm(Rotation.from_matrix(m).as_rotvec(), axis=-1)
    np.testing.assert_allclose(angle, np.arccos(np.clip(np.sum(un * vn, -1), -1, 1)), atol=1e-7)


def test_frame_from_two_vectors_is_exact_for_rotated_inputs():
    rot = random_rotations(3)
    a, b = np.array([1.0, 0.2, -0.1]), np.array([0.1, 1.0, 0.3])
    f_rest = R.frame_from_two_vectors(a, b)
    f_seen = R.frame_from_two_vectors(rot.apply(a), rot.apply(b))
    np.testing.assert_allclose(f_seen @ f_rest.T, rot.as_matrix(), atol=1e-12)


@FAST
@given(st.floats(-50, 50, allow_nan=False))
def test_yaw_conventions(theta):
    m = R.yaw_to_matrix(np.float64(theta))
    np.testing.assert_allclose(m, Rotation.from_euler("y", theta).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(m @ [0, 0, 1], [np.sin(theta), 0, np.cos(theta)], atol=1e-12)  # forward
    np.testing.assert_allclose(m @ [1, 0, 0], [np.cos(theta), 0, -np.sin(theta)], atol=1e-12)  # left
    np.testing.assert_allclose(R.quat_to_matrix(R.yaw_to_quat(np.float64(theta))), m, atol=1e-12)
    v = np.array([0.3, -0.7, 1.1])
    np.testing.assert_allclose(R.rotate_yaw(v, theta), m @ v, atol=1e-12)
    w = R.wrap_angle(np.float64(theta))
    assert -np.pi <= w < np.pi and abs(np.sin(w) - np.sin(theta)) < 1e-9 and abs(np.cos(w) - np.cos(theta)) < 1e-9
    np.testing.assert_allclose(np.sin(R.yaw_of_forward(m @ [0, 0, 1.0]) - theta), 0.0, atol=1e-12)


def test_numpy_and_jax_paths_agree_and_keep_dtype():
    rot = random_rotations(11)
    m = rot.as_matrix()
    q64 = R.matrix_to_quat(m)
    assert q64.dtype == np.float64 and isinstance(q64, np.ndarray)
    q32 = matrix_to_quat(jnp.asarray(m, jnp.float32))
    assert isinstance(q32, jax.Array) and q32.dtype == jnp.float32
    np.testing.assert_allclose(q32, q64, atol=3e-6)


def test_batched_leading_axes():
    rot = random_rotations(5)
    q = scipy_wxyz(rot).reshape(4, 16, 4)
    m = R.quat_to_matrix(q)
    assert m.shape == (4, 16, 3, 3)
    np.testing.assert_allclose(m.reshape(N, 3, 3), rot.as_matrix(), atol=1e-12)
    assert R.matrix_to_rot6d(m).shape == (4, 16, 6)
    with pytest.raises(Exception):
        R.quat_multiply(np.zeros((3, 4)), np.zeros((5, 4)))
