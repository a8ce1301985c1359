"""Motion features: exact round trips on random skeletons and motions, layout meaning, jit and batches."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from random_motions import random_motion

from scemos_jax import motion
from scemos_jax import rotations as R
from scemos_jax.motion import layout
from scemos_jax.motion.heading import body_heading
from scemos_jax.skeleton import rest_joints

FPS = 30.0
T = 96
SEEDS = st.integers(0, 2**32 - 1)
FAST = settings(max_examples=12, deadline=None)

encode_jit = jax.jit(lambda j: motion.features_from_joints(j, FPS))
decode_jit = jax.jit(lambda f, o: motion.joints_from_features(f, o, FPS))


def max_err(a, b):
    return float(np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64)).max())


@FAST
@given(SEEDS, st.booleans(), st.sampled_from([0.0, 0.01]))
def test_round_trip_host_any_motion(seed, lying, noise):
    joints = random_motion(np.random.default_rng(seed), T, FPS, lying=lying, noise=noise)
    features, origin = motion.features_from_joints(joints, FPS)
    assert features.shape == (T - 1, layout.FEATURE_DIM) and features.dtype == np.float32
    assert np.isfinite(features).all()
    assert max_err(motion.joints_from_features(features, origin, FPS), joints[:-1]) < 1e-4


@pytest.fixture(scope="session")
def long_motions():
    rng = np.random.default_rng(2024)
    return [random_motion(rng, 5000, FPS, lying=False), random_motion(rng, 5000, FPS, lying=True, noise=0.005)]


def test_round_trip_5000_frames_host(long_motions):
    for joints in long_motions:
        features, origin = motion.features_from_joints(joints, FPS)
        assert max_err(motion.joints_from_features(features, origin, FPS), joints[:-1]) < 1e-5


@pytest.fixture(scope="session")
def jit_round_trip(long_motions):
    """One jitted encode and decode of the (2, 5000, 22, 3) float32 batch (a single compile each)."""
    joints = np.stack(long_motions)
    features, origin = encode_jit(jnp.asarray(joints, jnp.float32))
    return joints, features, origin, decode_jit(features, origin)


def test_round_trip_5000_frames_jax_float32(jit_round_trip):
    joints, features, origin, decoded = jit_round_trip
    assert features.dtype == jnp.float32 and features.shape == (2, 4999, layout.FEATURE_DIM)
    assert isinstance(origin, motion.MotionOrigin) and origin.x.shape == (2,)
    assert max_err(decoded, joints[:, :-1]) < 1e-4


def test_jax_path_matches_host_path(jit_round_trip):
    joints, features, _, _ = jit_round_trip
    host, _ = motion.features_from_joints(joints, FPS)
    # Pose channels agree to float32 rounding (the yaw channels may differ where the heading
    # fallback flips near its threshold in one precision and not the other).
    static = np.r_[layout.ROOT_HEIGHT.start:layout.ROT6D.start]
    assert max_err(np.asarray(features)[..., static], host[..., static]) < 1e-4


@pytest.fixture(scope="session")
def batch():
    rng = np.random.default_rng(5)
    return np.stack([random_motion(rng, T, FPS, lying=bool(i % 2), noise=0.003) for i in range(4)])


def test_batches_host(batch):
    features, origin = motion.features_from_joints(batch, FPS)
    assert features.shape == (4, T - 1, layout.FEATURE_DIM) and origin.yaw.shape == (4,)
    for i in range(4):  # a batch equals its sequences one at a time
        f_i, o_i = motion.features_from_joints(batch[i], FPS)
        np.testing.assert_array_equal(features[i], f_i)
        assert o_i.yaw == origin.yaw[i]
    assert max_err(motion.joints_from_features(features, origin, FPS), batch[:, :-1]) < 1e-4


def test_origin_is_a_pytree_and_jit_decodes_host_features(long_motions, jit_round_trip):
    joints = np.stack(long_motions)[:, :1500]
    features, origin = motion.features_from_joints(joints, FPS)
    assert len(jax.tree_util.tree_leaves(origin)) == 3
    o32 = jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float32), origin)
    padded = np.concatenate([features, np.zeros((2, 4999 - 1499, layout.FEATURE_DIM), np.float32)], axis=1)
    # float32 jax decoding of host (float64-encoded) features: no shared rounding, so the error
    # grows with distance travelled; within 1e-4 m for 1500 frames (measured in docs/features.md).
    decoded = np.asarray(decode_jit(jnp.asarray(padded), o32))[:, :1499]
    assert max_err(decoded, joints[:, :-1]) < 1e-4


def rigid_walk(yaw_rate, speed, frames, fps, yaw0=0.3, start=(1.0, -2.0)):
    """The rest pose moving forward at `speed` m/s while turning at `yaw_rate` rad/s."""
    t = np.arange(frames) / fps
    yaw = yaw0 + yaw_rate * t
    step = np.stack([np.sin(yaw), np.cos(yaw)], -1) * speed / fps
    xz = np.asarray(start) + np.concatenate([np.zeros((1, 2)), np.cumsum(step[:-1], 0)])
    pose = rest_joints() - rest_joints()[0] * [1, 0, 1]
    joints = R.rotate_yaw(np.broadcast_to(pose, (frames, 22, 3)), yaw[:, None])
    joints[..., 0] += xz[:, None, 0]
    joints[..., 2] += xz[:, None, 1]
    return joints, yaw


@pytest.mark.parametrize("fps", [10.0, 30.0])
def test_channels_have_their_documented_meaning(fps):
    joints, yaw = rigid_walk(yaw_rate=0.8, speed=1.2, frames=40, fps=fps)
    f, origin = motion.features_from_joints(joints, fps)
    np.testing.assert_allclose(origin.yaw, yaw[0], atol=1e-12)
    np.testing.assert_allclose([origin.x, origin.z], [1.0, -2.0], atol=1e-12)
    np.testing.assert_allclose(f[:, layout.ROOT_YAW_VEL], 0.8, atol=1e-5)             # rad/s, any fps
    np.testing.assert_allclose(f[:, layout.ROOT_PLANAR_VEL], [[0.0, 1.2]] * 39, atol=1e-5)  # (left, forward) m/s
    np.testing.assert_allclose(f[:, layout.ROOT_HEIGHT], joints[:-1, 0, 1:2], atol=1e-6)  # world y
    # RIC: the rest pose relative to the root in the body frame (left = +x, forward = +z).
    ric = f[:, layout.RIC].reshape(-1, 21, 3)
    np.testing.assert_allclose(ric, np.broadcast_to((rest_joints() - rest_joints()[0])[1:], ric.shape), atol=1e-6)
    # Rotations of the rest pose are the identity; velocities of a rigid turn are finite per second.
    np.testing.assert_allclose(f[:, layout.ROT6D].reshape(-1, 21, 6), np.broadcast_to([1.0, 0, 0, 0, 1, 0], (39, 21, 6)),
                               atol=1e-6)
    vel = f[:, layout.JOINT_VEL].reshape(-1, 22, 3)
    np.testing.assert_allclose(vel[:, 0], np.broadcast_to([0.0, 0.0, 1.2], (39, 3)), atol=1e-5)
    np.testing.assert_allclose(f[:, layout.CONTACTS], 0.0)  # 1.2 m/s feet are not planted


def test_features_are_invariant_to_the_start_transform():
    joints = random_motion(np.random.default_rng(3), T, FPS, lying=True)
    moved = R.rotate_yaw(joints, 1.1) + np.array([3.0, 0.0, -7.0])
    f1, o1 = motion.features_from_joints(joints, FPS)
    f2, o2 = motion.features_from_joints(moved, FPS)
    assert max_err(f1, f2) < 2e-4
    assert abs(np.sin(o2.yaw - o1.yaw - 1.1)) < 1e-9


def test_heading_falls_back_when_lying_on_the_side():
    joints, yaw = rigid_walk(yaw_rate=0.0, speed=0.0, frames=6, fps=FPS, yaw0=0.7)
    # Frames 2..4: roll 90° about the forward axis, so the across vector is vertical.
    fwd = np.array([np.sin(0.7), 0.0, np.cos(0.7)])
    roll = R.axis_angle_to_matrix(fwd * (np.pi / 2))
    root = joints[:, :1]
    joints[2:5] = root[2:5] + (joints[2:5] - root[2:5]) @ roll.T
    heading = body_heading(joints)
    np.testing.assert_allclose(heading, 0.7, atol=1e-9)
    # Leading unusable frames take the first usable heading; none usable gives 0.
    np.testing.assert_allclose(body_heading(joints[2:]), 0.7, atol=1e-9)
    np.testing.assert_allclose(body_heading(joints[2:5]), 0.0)
    f, o = motion.features_from_joints(joints, FPS)
    assert max_err(motion.joints_from_features(f, o, FPS), joints[:-1]) < 1e-6


def test_yaw_velocity_is_a_wrapped_difference():
    joints, _ = rigid_walk(yaw_rate=3.0 * FPS / 10, speed=0.0, frames=30, fps=FPS, yaw0=3.0)  # crosses ±π
    f, o = motion.features_from_joints(joints, FPS)
    np.testing.assert_allclose(f[:, 0], 9.0, atol=1e-4)
    assert max_err(motion.joints_from_features(f, o, FPS), joints[:-1]) < 1e-6


def test_trajectory_helpers(batch):
    f, o = motion.features_from_joints(batch, FPS)
    yaw, root = motion.trajectory_from_features(f, o, FPS)
    np.testing.assert_allclose(root, batch[:, :-1, 0], atol=1e-5)
    assert yaw.shape == (4, T - 1)
    new = motion.with_trajectory(f, np.zeros((4, T - 1)), np.zeros((4, T - 1, 2)))
    assert np.all(new[..., :3] == 0) and np.array_equal(new[..., 3:], f[..., 3:])
    # Zero trajectory: the root stays at the origin with the origin's heading, the pose is unchanged.
    _, still = motion.trajectory_from_features(new, o, FPS)
    np.testing.assert_allclose(still[..., ::2], np.broadcast_to(np.stack([o.x, o.z], -1)[:, None], (4, T - 1, 2)))
    jf = jax.jit(lambda f, y, p: motion.with_trajectory(f, y, p))(jnp.asarray(f), jnp.ones((4, T - 1, 1)), jnp.ones((4, T - 1, 2)))
    assert np.all(np.asarray(jf)[..., :3] == 1)
    with pytest.raises(ValueError):
        motion.with_trajectory(f, np.zeros((4, T - 1)), np.zeros((4, T - 1, 3)))


def test_float64_features_on_request():
    joints = random_motion(np.random.default_rng(9), T, FPS, noise=0.01)
    f, o = motion.features_from_joints(joints, FPS, dtype=np.float64)
    assert f.dtype == np.float64
    assert max_err(motion.joints_from_features(f, o, FPS), joints[:-1]) < 1e-9


def test_bad_shapes_raise_clear_errors():
    bad = random_motion(np.random.default_rng(1), 10, FPS)
    bad[4, 3, 1] = np.nan
    with pytest.raises(ValueError, match="not finite.*4"):
        motion.features_from_joints(bad, FPS)
    with pytest.raises(ValueError, match="22, 3"):
        motion.features_from_joints(np.zeros((10, 21, 3)), FPS)
    with pytest.raises(ValueError, match="T>=2"):
        motion.features_from_joints(np.zeros((1, 22, 3)), FPS)
    with pytest.raises(ValueError, match="263"):
        motion.joints_from_features(np.zeros((10, 262)), motion.MotionOrigin(0.0, 0.0, 0.0), FPS)


def test_contacts_speed_and_height_rule():
    joints = np.broadcast_to(rest_joints(), (5, 22, 3)).copy()
    joints[3:, 7, 0] += 0.1  # left ankle moves 0.1 m in one frame: 3 m/s at 30 fps
    c = motion.foot_contacts(joints, FPS)
    assert c.shape == (4, 4) and c.dtype == np.float32
    np.testing.assert_array_equal(c[:, 0], [1, 1, 0, 1])  # the move is between frames 2 and 3
    np.testing.assert_array_equal(c[:, 1:], 1)
    # On a raised floor the same still feet are in contact; under a lower floor they are too high.
    lifted = joints + [0, 0.4, 0]
    np.testing.assert_array_equal(motion.foot_contacts(lifted, FPS, ground_height=np.full(5, 0.4))[:, 1:], 1)
    np.testing.assert_array_equal(motion.foot_contacts(lifted, FPS, ground_height=np.zeros(5)), 0)
    per_foot = np.zeros((5, 4)) + [0.4, 0.4, 0.0, 0.0]
    np.testing.assert_array_equal(motion.foot_contacts(lifted, FPS, ground_height=per_foot)[:, 2:], 0)


def test_resample_stride_and_interpolation():
    rng = np.random.default_rng(0)
    joints = rng.normal(size=(31, 22, 3))
    np.testing.assert_array_equal(motion.resample(joints, 30, 10), joints[::3])
    np.testing.assert_array_equal(motion.resample(joints, 30, 30), joints)
    out = motion.resample(joints, 30, 20)
    t_src, t_dst = np.arange(31) / 30, np.arange(len(out)) / 20
    assert len(out) == 21 and t_dst[-1] <= t_src[-1]
    np.testing.assert_allclose(out[:, 5, 1], np.interp(t_dst, t_src, joints[:, 5, 1]), atol=1e-12)
    up = motion.resample(joints, 10, 30)
    assert len(up) == 91
    np.testing.assert_allclose(up[::3], joints, atol=1e-12)
    feats = rng.normal(size=(30, 263))
    np.testing.assert_array_equal(motion.resample(feats, 30, 15, axis=0), feats[::2])
    with pytest.raises(ValueError):
        motion.resample(joints, 0, 10)
