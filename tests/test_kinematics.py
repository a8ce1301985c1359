"""Forward kinematics against a float64 numpy loop; IK round trips on random skeletons and poses."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from random_motions import random_motion, random_skeleton
from scipy.spatial.transform import Rotation

from scemos_jax import kinematics as K
from scemos_jax import skeleton as S

SEEDS = st.integers(0, 2**32 - 1)
FAST = settings(max_examples=10, deadline=None)
B = 8


def reference_fk(local, root, offsets):
    """Plain float64 loop over frames and joints."""
    out = np.zeros(local.shape[:-2] + (3,))
    for b in range(local.shape[0]):
        world = [None] * 22
        for j in range(22):
            p = S.PARENTS[j]
            if p < 0:
                world[j] = local[b, j]
                out[b, j] = root[b]
            else:
                world[j] = world[p] @ local[b, j]
                out[b, j] = out[b, p] + world[p] @ offsets[b, j]
    return out


def random_pose(seed):
    rng = np.random.default_rng(seed)
    local = Rotation.random(B * 22, random_state=seed % 2**31).as_matrix().reshape(B, 22, 3, 3)
    offsets = np.stack([random_skeleton(rng) for _ in range(B)])
    return local, rng.normal(size=(B, 3)), offsets


fk_jit = jax.jit(K.forward_kinematics)
ik_fk_jit = jax.jit(lambda p, o: K.forward_kinematics(*K.inverse_kinematics(p, o), o))


@FAST
@given(SEEDS)
def test_fk_matches_numpy_reference(seed):
    local, root, offsets = random_pose(seed)
    ref = reference_fk(local, root, offsets)
    np.testing.assert_allclose(K.forward_kinematics(local, root, offsets), ref, atol=1e-12)
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    np.testing.assert_allclose(fk_jit(f32(local), f32(root), f32(offsets)), ref, atol=2e-5)
    # Shared (22, 3) offsets broadcast over the batch.
    np.testing.assert_allclose(K.forward_kinematics(local, root, offsets[0]),
                               reference_fk(local, root, np.broadcast_to(offsets[0], offsets.shape)), atol=1e-12)


def test_fk_is_differentiable():
    local, root, offsets = (jnp.asarray(a, jnp.float32) for a in random_pose(1))

    @jax.jit
    def grads(local, root, offsets):
        g_root = jax.grad(lambda r: K.forward_kinematics(local, r, offsets)[..., 0].sum())(root)
        g_off = jax.jacobian(lambda o: K.forward_kinematics(local[0], root[0], o)[20])(offsets[0])
        return g_root, g_off

    g_root, g_off = grads(local, root, offsets)
    np.testing.assert_allclose(g_root, np.tile([22.0, 0, 0], (B, 1)), atol=1e-5)  # every joint moves with the root
    # d(left wrist)/d(left elbow's offset) is the elbow's parent world rotation (shoulder).
    _, world = K.forward_kinematics_full(np.asarray(local[0], np.float64), np.asarray(root[0]), np.asarray(offsets[0]))
    np.testing.assert_allclose(g_off[:, 18, :], world[16], atol=1e-5)


@FAST
@given(SEEDS)
def test_ik_round_trip_exact_with_own_offsets(seed):
    local, root, offsets = random_pose(seed)
    joints = K.forward_kinematics(local, root, offsets)
    rec_local, rec_root = K.inverse_kinematics(joints, offsets)
    np.testing.assert_allclose(K.forward_kinematics(rec_local, rec_root, offsets), joints, atol=1e-10)
    np.testing.assert_allclose(np.swapaxes(rec_local, -1, -2) @ rec_local, np.broadcast_to(np.eye(3), rec_local.shape),
                               atol=1e-10)
    # float32 jax path: within 1e-4 m.
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    err = np.abs(np.asarray(ik_fk_jit(f32(joints), f32(offsets))) - joints).max()
    assert err < 1e-4, err


@FAST
@given(SEEDS)
def test_bone_offsets_recover_template_direction_skeletons(seed):
    rng = np.random.default_rng(seed)
    tpl = S.rest_template()
    lengths = np.linalg.norm(tpl, axis=-1, keepdims=True) * rng.uniform(0.8, 1.25, size=(22, 1))
    offsets = tpl / np.maximum(np.linalg.norm(tpl, axis=-1, keepdims=True), 1e-12) * lengths
    joints = random_motion(rng, 40, offsets=offsets)
    est = K.bone_offsets(joints)
    np.testing.assert_allclose(est, offsets, atol=1e-12)
    rec = K.forward_kinematics(*K.inverse_kinematics(joints, est), est)
    np.testing.assert_allclose(rec, joints, atol=1e-10)


def test_ik_with_varying_bone_lengths_keeps_directions():
    """Non-rigid input (per-frame jitter): each single-child bone keeps its observed direction and takes
    the median length; errors are then bounded by the length deviations along the chain (documented)."""
    rng = np.random.default_rng(7)
    joints = random_motion(rng, 60, noise=0.005)
    offsets = K.bone_offsets(joints)
    rec = K.forward_kinematics(*K.inverse_kinematics(joints, offsets), offsets)
    np.testing.assert_allclose(K.bone_lengths(rec), np.broadcast_to(np.linalg.norm(offsets, axis=-1), (60, 22)), atol=1e-12)
    for j, parent in enumerate(S.PARENTS):
        if parent <= 0 or len(S.CHILDREN[parent]) != 1:
            continue  # bones leaving the two branching joints fit a plane, not a direction
        seen, got = joints[:, j] - joints[:, parent], rec[:, j] - rec[:, parent]
        cos = np.sum(seen * got, -1) / np.linalg.norm(seen, axis=-1) / np.linalg.norm(got, axis=-1)
        assert cos.min() > 1 - 1e-12, (j, cos.min())
    err = np.linalg.norm(rec - joints, axis=-1)
    assert err.max() < 0.1 and err.mean() < 0.03  # ~5 mm jitter per joint, compounded along chains


def test_rest_template_shape_and_stature():
    off = S.rest_template(1.7)
    assert off.shape == (22, 3) and np.all(off[0] == 0)
    joints = S.rest_joints(1.7)
    np.testing.assert_allclose(joints[S.HEAD, 1] + S.REST_HEAD_TOP, 1.7, atol=1e-9)
    np.testing.assert_allclose(joints[0, 1], S.REST_PELVIS_HEIGHT, atol=1e-9)
    np.testing.assert_allclose(S.rest_template(1.9), off * 1.9 / 1.7)
    assert joints[S.LEFT_HIP, 0] > 0 and joints[S.LEFT_SHOULDER, 0] > 0  # left is +x
    assert joints[10, 2] > joints[7, 2]  # toes point forward (+z)
    np.testing.assert_allclose(joints[[1, 4, 7, 10, 13, 16, 18, 20]] * [-1, 1, 1],
                               joints[[2, 5, 8, 11, 14, 17, 19, 21]], atol=1e-12)  # symmetric
    # The rest pose is its own IK fixed point: all local rotations are the identity.
    local, _ = K.inverse_kinematics(joints, off)
    np.testing.assert_allclose(local, np.broadcast_to(np.eye(3), (22, 3, 3)), atol=1e-12)
