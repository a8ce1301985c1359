"""Root trajectory <-> (yaw velocity, body-frame planar velocity): encoding with error feedback.

Decoding integrates, for frame t -> t+1 (dt = 1/fps):
    yaw[t+1]  = yaw[t] + yaw_vel[t]·dt
    root[t+1] = root[t] + (left(yaw[t])·v_left[t] + forward(yaw[t])·v_forward[t])·dt
Encoding runs the decoder alongside: each velocity is computed from the *decoded* state of frame t
to the true state of frame t+1, after rounding to the feature dtype, so rounding errors never
accumulate: the decoded trajectory stays within one rounding of the truth for any length.

Two implementations with the same arithmetic:
- host (numpy, float64 state; velocities rounded to float32): exact to ~1e-9 m for any length;
- jax (`lax.scan`, the working dtype: float32 unless x64 is on; yaw kept wrapped to [-π, π) so
  float32 keeps its resolution); the encoder and decoder share one step function.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from scemos_jax.motion import layout
from scemos_jax.motion.origin import MotionOrigin
from scemos_jax.rotations import array_namespace, wrap_angle

# `with_trajectory` relies on the trajectory channels being the first three.
assert (layout.ROOT_YAW_VEL.start, layout.ROOT_YAW_VEL.stop, layout.ROOT_PLANAR_VEL.stop) == (0, 1, 3)


def _body_to_world(xp, c, s, v_left, v_fwd):
    """World (x, z) of body-frame (left, forward) components, for yaw with cos c, sin s."""
    return v_left * c + v_fwd * s, -v_left * s + v_fwd * c


def _world_to_body(xp, c, s, dx, dz):
    """Body-frame (left, forward) components of world (x, z)."""
    return dx * c - dz * s, dx * s + dz * c


def body_from_world(pose, xz) -> np.ndarray:
    """World (x, z) (B, 2) -> (left, forward) metres (B, 2) in the body frame of pose (B, 3) (x, z, yaw)."""
    pose, xz = np.asarray(pose, np.float64), np.asarray(xz, np.float64)
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    return np.stack(_world_to_body(np, c, s, xz[:, 0] - pose[:, 0], xz[:, 1] - pose[:, 1]), axis=1)


def world_from_body(pose, goal) -> np.ndarray:
    """Inverse of `body_from_world`: (left, forward) (B, 2) in pose (B, 3)'s frame -> world (x, z) (B, 2)."""
    pose, goal = np.asarray(pose, np.float64), np.asarray(goal, np.float64)
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    dx, dz = _body_to_world(np, c, s, goal[:, 0], goal[:, 1])
    return np.stack([pose[:, 0] + dx, pose[:, 1] + dz], axis=1)


# ---------------------------------------------------------------------------- host (numpy float64)


def encode_host(yaw, root_xz, fps: float, dtype=np.float32):
    """Velocities from headings (..., T) and root (x, z) (..., T, 2), host path.

    Returns yaw_vel (..., T-1) rad/s, planar (..., T-1, 2) m/s as (left, forward), both `dtype`,
    and the decoded headings (..., T-1) float64 (the body frames the other features must use).
    """
    yaw = np.asarray(yaw, np.float64)
    root_xz = np.asarray(root_xz, np.float64)
    dtype = np.dtype(dtype).type
    batch, frames = yaw.shape[:-1], yaw.shape[-1]
    flat_yaw = yaw.reshape(-1, frames)
    flat_xz = root_xz.reshape(-1, frames, 2)
    # One sequence steps in Python floats (fast scalars); a batch steps in (B,) arrays.
    rows = [_encode_one(flat_yaw[0], flat_xz[0], float(fps), dtype)] if len(flat_yaw) == 1 else None
    vy, vl, vf, yh = rows[0] if rows else _encode_batch(flat_yaw, flat_xz, float(fps), dtype)
    n = frames - 1
    return (vy.reshape(batch + (n,)), np.stack([vl, vf], -1).reshape(batch + (n, 2)),
            yh.reshape(batch + (n,)))


def _encode_one(yaw, xz, fps, dtype):
    """Scalar error-feedback loop for one sequence: yaw (T,), xz (T, 2) float64."""
    n = len(yaw) - 1
    out_vy, out_vl, out_vf, out_y = (np.empty(n, dtype), np.empty(n, dtype), np.empty(n, dtype),
                                     np.empty(n, np.float64))
    rnd = dtype if dtype != np.float64 else float
    y, x, z = float(yaw[0]), float(xz[0, 0]), float(xz[0, 1])
    yaw_l, x_l, z_l = yaw.tolist(), xz[:, 0].tolist(), xz[:, 1].tolist()
    two_pi = 2.0 * math.pi
    for t in range(n):
        out_y[t] = y
        vy = float(rnd(math.remainder(yaw_l[t + 1] - y, two_pi) * fps))
        c, s = math.cos(y), math.sin(y)
        vl, vf = _world_to_body(None, c, s, x_l[t + 1] - x, z_l[t + 1] - z)
        vl, vf = float(rnd(vl * fps)), float(rnd(vf * fps))
        out_vy[t], out_vl[t], out_vf[t] = vy, vl, vf
        dx, dz = _body_to_world(None, c, s, vl, vf)
        x, z, y = x + dx / fps, z + dz / fps, y + vy / fps
    return out_vy, out_vl, out_vf, out_y


def _encode_batch(yaw, xz, fps, dtype):
    """Vectorised error-feedback loop: yaw (B, T), xz (B, T, 2) float64 -> four (B, T-1) arrays."""
    b, n = yaw.shape[0], yaw.shape[1] - 1
    out_vy, out_vl, out_vf = (np.empty((b, n), dtype) for _ in range(3))
    out_y = np.empty((b, n), np.float64)
    y, x, z = yaw[:, 0].copy(), xz[:, 0, 0].copy(), xz[:, 0, 1].copy()
    for t in range(n):
        out_y[:, t] = y
        vy = (wrap_angle(yaw[:, t + 1] - y) * fps).astype(dtype).astype(np.float64)
        c, s = np.cos(y), np.sin(y)
        vl, vf = _world_to_body(np, c, s, xz[:, t + 1, 0] - x, xz[:, t + 1, 1] - z)
        vl, vf = (vl * fps).astype(dtype).astype(np.float64), (vf * fps).astype(dtype).astype(np.float64)
        out_vy[:, t], out_vl[:, t], out_vf[:, t] = vy, vl, vf
        dx, dz = _body_to_world(np, c, s, vl, vf)
        x, z, y = x + dx / fps, z + dz / fps, y + vy / fps
    return out_vy, out_vl, out_vf, out_y


def decode_host(yaw_vel, planar, origin: MotionOrigin, fps: float):
    """Headings (..., N) and root (x, z) (..., N, 2), float64, of frames 0..N-1 (N = len of velocities)."""
    yaw_vel = np.asarray(yaw_vel).astype(np.float64)
    planar = np.asarray(planar).astype(np.float64)
    fps = float(fps)
    yaw0 = np.asarray(origin.yaw, np.float64)[..., None]
    steps = np.concatenate([np.broadcast_to(yaw0, yaw_vel.shape[:-1] + (1,)), yaw_vel[..., :-1] / fps], -1)
    yaw = np.cumsum(steps, axis=-1)
    c, s = np.cos(yaw), np.sin(yaw)
    dx, dz = _body_to_world(np, c, s, planar[..., 0], planar[..., 1])
    start = [np.broadcast_to(np.asarray(v, np.float64)[..., None], yaw.shape[:-1] + (1,)) for v in (origin.x, origin.z)]
    x = np.cumsum(np.concatenate([start[0], dx[..., :-1] / fps], -1), axis=-1)
    z = np.cumsum(np.concatenate([start[1], dz[..., :-1] / fps], -1), axis=-1)
    return yaw, np.stack([x, z], axis=-1)


# ---------------------------------------------------------------------------- jax (lax.scan)


def _advance(yaw, x, z, vy, vl, vf, fps):
    """One decoder step in the working dtype (shared by the jax encoder and decoder)."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    dx, dz = _body_to_world(jnp, c, s, vl, vf)
    return wrap_angle(yaw + vy / fps), x + dx / fps, z + dz / fps


def encode_jax(yaw, root_xz, fps: float):
    """jax path of `encode_host`: returns yaw_vel (..., T-1), planar (..., T-1, 2), decoded headings (..., T-1)."""
    fps = float(fps)
    yaw0 = yaw[..., 0]  # not re-wrapped: the decoder must start from the very same bits

    def step(carry, target):
        y, x, z = carry
        ty, tx, tz = target
        vy = wrap_angle(ty - y) * fps
        c, s = jnp.cos(y), jnp.sin(y)
        vl, vf = _world_to_body(jnp, c, s, tx - x, tz - z)
        vl, vf = vl * fps, vf * fps
        return _advance(y, x, z, vy, vl, vf, fps), (vy, vl, vf, y)

    targets = (jnp.moveaxis(yaw[..., 1:], -1, 0), jnp.moveaxis(root_xz[..., 1:, 0], -1, 0),
               jnp.moveaxis(root_xz[..., 1:, 1], -1, 0))
    _, (vy, vl, vf, y) = jax.lax.scan(step, (yaw0, root_xz[..., 0, 0], root_xz[..., 0, 1]), targets)
    vy, vl, vf, y = (jnp.moveaxis(a, 0, -1) for a in (vy, vl, vf, y))
    return vy, jnp.stack([vl, vf], axis=-1), y


def decode_jax(yaw_vel, planar, origin: MotionOrigin, fps: float):
    """jax path of `decode_host`: headings (..., N) (wrapped) and root (x, z) (..., N, 2)."""
    fps = float(fps)
    dtype = planar.dtype
    batch = yaw_vel.shape[:-1]

    def step(carry, vel):
        y, x, z = carry
        return _advance(y, x, z, *vel, fps), carry

    init = tuple(jnp.broadcast_to(jnp.asarray(v, dtype), batch) for v in (origin.yaw, origin.x, origin.z))
    vel = (jnp.moveaxis(yaw_vel, -1, 0), jnp.moveaxis(planar[..., 0], -1, 0), jnp.moveaxis(planar[..., 1], -1, 0))
    _, (y, x, z) = jax.lax.scan(step, init, vel)
    y, x, z = (jnp.moveaxis(a, 0, -1) for a in (y, x, z))
    return y, jnp.stack([x, z], axis=-1)


# ---------------------------------------------------------------------------- slice-level helpers


def is_traced(*values):
    return any(isinstance(v, jax.core.Tracer) for v in jax.tree_util.tree_leaves(values))


def trajectory_from_features(features, origin: MotionOrigin, fps: float):
    """Integrated root trajectory of features (..., N, 263): headings (..., N) rad, root (..., N, 3) m.

    Host inputs use the float64 numpy decoder; traced inputs the jax one.
    """
    use_jax = is_traced(features, origin)
    xp = jnp if use_jax else np
    features = features if use_jax else np.asarray(features)
    yaw_vel = features[..., layout.ROOT_YAW_VEL][..., 0]
    planar = features[..., layout.ROOT_PLANAR_VEL]
    decode = decode_jax if use_jax else decode_host
    yaw, xz = decode(yaw_vel, planar, origin, fps)
    height = features[..., layout.ROOT_HEIGHT].astype(xz.dtype)
    return yaw, xp.concatenate([xz[..., :1], height, xz[..., 1:]], axis=-1)


def with_trajectory(features, yaw_vel, planar_vel):
    """Features (..., N, 263) with the root trajectory channels replaced.

    yaw_vel: (..., N) or (..., N, 1) rad/s; planar_vel: (..., N, 2) m/s as (left, forward).
    """
    xp = array_namespace(features, yaw_vel, planar_vel)
    features, yaw_vel, planar_vel = xp.asarray(features), xp.asarray(yaw_vel), xp.asarray(planar_vel)
    if yaw_vel.ndim == features.ndim - 1:
        yaw_vel = yaw_vel[..., None]
    if yaw_vel.shape[-1] != 1 or planar_vel.shape[-1] != 2 or yaw_vel.shape[:-1] != features.shape[:-1] \
            or planar_vel.shape[:-1] != features.shape[:-1]:
        raise ValueError(f"with_trajectory: features {features.shape} need yaw_vel (..., N[, 1]) and planar_vel "
                         f"(..., N, 2), got {yaw_vel.shape} and {planar_vel.shape}")
    dtype = features.dtype
    return xp.concatenate([yaw_vel.astype(dtype), planar_vel.astype(dtype), features[..., 3:]], axis=-1)
