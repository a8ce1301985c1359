"""Random skeletons and plausible motions for the rotation, kinematics and feature tests (float64 numpy).

Motions are FK of smooth random local rotations on a random skeleton, driven along a random walk
with turning; `lying` tips the pelvis onto its side (hip across vector vertical) or back; `noise`
adds per-frame jitter so bones are not rigid (like captured or regressed joints).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from scemos_jax import kinematics, skeleton


def random_skeleton(rng: np.random.Generator) -> np.ndarray:
    """Rest offsets (22, 3): the template at a random height, each bone rescaled and re-aimed a little."""
    off = skeleton.rest_template(rng.uniform(1.4, 2.0))
    scale = rng.uniform(0.85, 1.15, size=(22, 1))
    tilt = Rotation.from_rotvec(rng.normal(scale=0.1, size=(22, 3))).as_matrix()
    return np.einsum("jab,jb->ja", tilt, off) * scale


def _smooth(rng, t, dims, amplitude, freq=(0.2, 1.5), terms=3):
    """Sum of random sinusoids: (T, *dims)."""
    out = np.zeros((len(t),) + dims)
    for _ in range(terms):
        f = rng.uniform(*freq, size=dims)
        phase = rng.uniform(0, 2 * np.pi, size=dims)
        a = rng.uniform(-1, 1, size=dims) * amplitude / terms
        out += a * np.sin(2 * np.pi * f * t.reshape((-1,) + (1,) * len(dims)) + phase)
    return out


def random_motion(rng: np.random.Generator, frames: int, fps: float = 30.0, lying: bool = False,
                  noise: float = 0.0, offsets: np.ndarray | None = None) -> np.ndarray:
    """World joints (frames, 22, 3) float64 of a random plausible motion."""
    off = random_skeleton(rng) if offsets is None else offsets
    t = np.arange(frames) / fps
    local = Rotation.from_rotvec(_smooth(rng, t, (22, 3), 0.9).reshape(-1, 3)).as_matrix().reshape(frames, 22, 3, 3)
    yaw_rate = _smooth(rng, t, (), 2.5, freq=(0.02, 0.4))  # rad/s, turns of either sign
    yaw = rng.uniform(-np.pi, np.pi) + np.cumsum(yaw_rate) / fps
    speed = np.abs(_smooth(rng, t, (), 3.0, freq=(0.02, 0.3)))  # m/s forward
    side = _smooth(rng, t, (), 0.6, freq=(0.05, 0.5))
    fwd = np.stack([np.sin(yaw), np.cos(yaw)], -1)
    left = np.stack([np.cos(yaw), -np.sin(yaw)], -1)
    xz = rng.uniform(-5, 5, size=2) + np.cumsum(fwd * speed[:, None] + left * side[:, None], axis=0) / fps
    height = 0.9 + _smooth(rng, t, (), 0.1)
    root_rot = Rotation.from_euler("y", yaw[:, None])
    if lying:
        # Roll onto one side (about the forward axis) or onto the back (about the left axis).
        roll = np.pi / 2 * np.clip(1.5 * np.sin(2 * np.pi * 0.05 * t + rng.uniform(0, 6)), -1, 1)
        axis = rng.integers(2)
        tip = Rotation.from_euler("zx"[axis], roll[:, None])
        root_rot = root_rot * tip
        height = 0.35 + 0.55 * (1 - np.abs(roll) / (np.pi / 2)) + _smooth(rng, t, (), 0.05)
    local[:, 0] = (root_rot * Rotation.from_rotvec(_smooth(rng, t, (3,), 0.3))).as_matrix()
    root = np.stack([xz[:, 0], height, xz[:, 1]], -1)
    joints = kinematics.forward_kinematics(local, root, off)
    if noise:
        joints = joints + rng.normal(scale=noise, size=joints.shape)
    return joints
