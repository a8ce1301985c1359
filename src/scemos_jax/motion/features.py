"""Exactly invertible 263-d motion features (layout in motion/layout.py, described in docs/features.md).

Feature frame t (0 <= t < T-1) describes joint frame t and the step to t+1:
  yaw velocity, body-frame root planar velocity (from the trajectory encoder with error feedback),
  world root height, root-relative joints in the body frame, local 6D rotations from IK, joint
  velocities in the body frame, foot contacts.
The body frame of frame t uses the decoded heading, so decoding (trajectory integration, then
root + R_y(yaw)·ric) returns the input joints to rounding, for any length.

Two paths with one API: numpy/host inputs run in float64 numpy and return float32 features with
float64 origins; traced inputs (inside `jax.jit`) run in jax.numpy with `lax.scan` integration in the
working dtype. `features_from_joints_jax` / `joints_from_features_jax` force the jax path.
"""

from __future__ import annotations

import numpy as np

from scemos_jax import kinematics, rotations
from scemos_jax.motion import layout, trajectory
from scemos_jax.motion.contacts import foot_contacts
from scemos_jax.motion.heading import body_heading
from scemos_jax.motion.origin import MotionOrigin
from scemos_jax.skeleton import NUM_JOINTS


def _check_joints(joints):
    if joints.ndim < 3 or tuple(joints.shape[-2:]) != (NUM_JOINTS, 3) or joints.shape[-3] < 2:
        raise ValueError(f"features_from_joints: expected joints (..., T>=2, 22, 3), got {tuple(joints.shape)}")


def _check_features(features):
    if features.ndim < 2 or features.shape[-1] != layout.FEATURE_DIM or features.shape[-2] < 1:
        raise ValueError(f"joints_from_features: expected features (..., N>=1, {layout.FEATURE_DIM}), "
                         f"got {tuple(features.shape)}")


def _pose_features(xp, joints, yaw_hat, fps, ground_height):
    """All channels but the trajectory, in working precision: (..., T-1, 260) after root height."""
    pose = joints[..., :-1, :, :]
    root = pose[..., 0, :]
    to_body = -yaw_hat[..., None]
    ric = rotations.rotate_yaw(pose[..., 1:, :] - root[..., None, :], to_body)
    vel = rotations.rotate_yaw(joints[..., 1:, :, :] - pose, to_body) * float(fps)
    offsets = kinematics.bone_offsets(joints)
    local, _ = kinematics.inverse_kinematics(pose, offsets[..., None, :, :])
    rot6d = rotations.matrix_to_rot6d(local[..., 1:, :, :])
    contacts = foot_contacts(joints, fps, ground_height).astype(joints.dtype)
    lead = pose.shape[:-2]
    return [root[..., 1:2], ric.reshape(lead + (63,)), rot6d.reshape(lead + (126,)),
            vel.reshape(lead + (66,)), contacts]


_ORDER = (layout.ROOT_YAW_VEL, layout.ROOT_PLANAR_VEL, layout.ROOT_HEIGHT, layout.RIC, layout.ROT6D,
          layout.JOINT_VEL, layout.CONTACTS)
# The blocks are concatenated in this order; the layout must tile 0..FEATURE_DIM without gaps.
assert [s.start for s in _ORDER[1:]] == [s.stop for s in _ORDER[:-1]] and _ORDER[-1].stop == layout.FEATURE_DIM


def _features_host(joints, fps, ground_height, dtype):
    joints = np.asarray(joints, dtype=np.float64)
    _check_joints(joints)
    if not np.isfinite(joints).all():
        bad = np.argwhere(~np.isfinite(joints).all(axis=(-1, -2)))[0]
        raise ValueError(f"features_from_joints: joints are not finite (first at frame index {tuple(bad)})")
    yaw = body_heading(joints)
    root_xz = joints[..., 0, ::2]
    yaw_vel, planar, yaw_hat = trajectory.encode_host(yaw, root_xz, fps, dtype=dtype)
    ground = None if ground_height is None else np.asarray(ground_height, np.float64)
    blocks = [yaw_vel[..., None], planar] + _pose_features(np, joints, yaw_hat, fps, ground)
    features = np.concatenate([b.astype(dtype) for b in blocks], axis=-1)
    origin = MotionOrigin(x=root_xz[..., 0, 0].copy(), z=root_xz[..., 0, 1].copy(), yaw=yaw[..., 0].copy())
    return features, origin


def features_from_joints_jax(joints, fps: float, ground_height=None):
    """jax.numpy path of `features_from_joints` (jit-able; `fps` must be a Python number)."""
    import jax.numpy as jnp

    joints = jnp.asarray(joints)
    _check_joints(joints)
    yaw = body_heading(joints)
    root_xz = joints[..., 0, ::2]
    yaw_vel, planar, yaw_hat = trajectory.encode_jax(yaw, root_xz, fps)
    ground = None if ground_height is None else jnp.asarray(ground_height, joints.dtype)
    blocks = [yaw_vel[..., None], planar] + _pose_features(jnp, joints, yaw_hat, fps, ground)
    features = jnp.concatenate(blocks, axis=-1)
    return features, MotionOrigin(x=root_xz[..., 0, 0], z=root_xz[..., 0, 1], yaw=yaw[..., 0])


def features_from_joints(joints, fps: float, ground_height=None, dtype=np.float32):
    """Features (..., T-1, 263) and the removed origin of world joints (..., T, 22, 3) at `fps`.

    joints: metres, y up; fps: frames per second of `joints` (velocities are per second);
    ground_height: optional (..., T) or (..., T, 4) surface height under the feet for the contact
    rule (motion/contacts.py); dtype: feature dtype of the host path (the trajectory encoder rounds
    to it, so cast nothing afterwards). Traced inputs take the jax path.
    """
    if trajectory.is_traced(joints, ground_height):
        return features_from_joints_jax(joints, fps, ground_height)
    return _features_host(joints, fps, ground_height, dtype)


def _assemble_joints(xp, features, yaw, root_xz):
    lead = features.shape[:-1]
    ric = features[..., layout.RIC].reshape(lead + (NUM_JOINTS - 1, 3)).astype(root_xz.dtype)
    height = features[..., layout.ROOT_HEIGHT].astype(root_xz.dtype)
    root = xp.concatenate([root_xz[..., :1], height, root_xz[..., 1:]], axis=-1)
    rest = root[..., None, :] + rotations.rotate_yaw(ric, yaw[..., None])
    return xp.concatenate([root[..., None, :], rest], axis=-2)


def joints_from_features_jax(features, origin: MotionOrigin, fps: float):
    """jax.numpy path of `joints_from_features` (jit-able; `fps` must be a Python number)."""
    import jax.numpy as jnp

    features = jnp.asarray(features)
    _check_features(features)
    yaw, root_xz = trajectory.decode_jax(features[..., 0], features[..., layout.ROOT_PLANAR_VEL], origin, fps)
    return _assemble_joints(jnp, features, yaw, root_xz)


def joints_from_features(features, origin: MotionOrigin, fps: float):
    """World joints (..., N, 22, 3) of the first N frames encoded in features (..., N, 263).

    origin: the `MotionOrigin` returned with the features (fields broadcast over the batch);
    fps: the frame rate the features were made at. Host inputs decode in float64 numpy (float64
    output); traced inputs take the jax path.
    """
    if trajectory.is_traced(features, origin):
        return joints_from_features_jax(features, origin, fps)
    features = np.asarray(features)
    _check_features(features)
    yaw, root_xz = trajectory.decode_host(features[..., 0], features[..., layout.ROOT_PLANAR_VEL], origin, fps)
    return _assemble_joints(np, features, yaw, root_xz)
