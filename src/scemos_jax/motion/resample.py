"""Change the frame rate of a motion.

An integer ratio src/dst keeps every k-th frame starting at frame 0 (as the released code
sub-samples 30 fps to 10 by 3). Any other ratio interpolates linearly at times i/dst_fps that lie
within the clip (so bones between frames shorten slightly on fast motion).
"""

from __future__ import annotations

import math

import numpy as np

from scemos_jax.rotations import array_namespace


def resample(joints, src_fps: float, dst_fps: float, axis: int = -3):
    """The motion `joints` (time along `axis`; default (..., T, 22, 3)) re-timed from src_fps to dst_fps."""
    if not (src_fps > 0 and dst_fps > 0 and math.isfinite(src_fps) and math.isfinite(dst_fps)):
        raise ValueError(f"resample: frame rates must be positive, got {src_fps} -> {dst_fps}")
    xp = array_namespace(joints)
    joints = xp.asarray(joints)
    axis = axis % joints.ndim
    n_src = joints.shape[axis]
    ratio = float(src_fps) / float(dst_fps)
    stride = round(ratio)
    if stride >= 1 and abs(ratio - stride) < 1e-9:
        return xp.take(joints, xp.arange(0, n_src, stride), axis=axis)
    if n_src < 2:
        return joints
    n_dst = int(math.floor((n_src - 1) / ratio + 1e-9)) + 1
    pos = np.arange(n_dst) * ratio
    lo = np.clip(np.floor(pos).astype(np.int64), 0, n_src - 2)
    w = (pos - lo).reshape((-1,) + (1,) * (joints.ndim - axis - 1))
    a, b = xp.take(joints, xp.asarray(lo), axis=axis), xp.take(joints, xp.asarray(lo + 1), axis=axis)
    w = xp.asarray(w.astype(np.float64 if joints.dtype == np.float64 else np.float32))
    return a + (b - a) * w


def model_frame_count(num_capture_frames: int, src_fps: float, model_fps: float) -> int:
    """Model-rate joint frames that `resample` makes from `num_capture_frames` frames."""
    probe = np.zeros((int(num_capture_frames), 1, 1), np.float32)
    return int(resample(probe, float(src_fps), float(model_fps)).shape[0])
