"""Training windows at the model frame rate, and the frames whose height maps each token reads.

A sequence's joints (T, 22, 3) at capture rate are resampled to `config.data.fps`, giving T_m
model frames and T_m − 1 feature frames (feature frame f describes joint frame f and the step to
f + 1). A window is `window` (80) consecutive feature frames starting at a multiple of `stride`
(default one token, 4 frames); the last window of a sequence is shifted back to end at its last
feature frame so no tail is lost. Sequences shorter than a window give no windows.

Token t of a window starting at s covers feature frames s + 4t … s + 4t + 3; its decoder input is
the height map at the root pose of the last frame of token t − 1, i.e. feature frame s + 4t − 1
(token 0: frame s, the window's first frame) — see `token_map_frames`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from scemos_jax.motion import MotionOrigin, features_from_joints, resample, trajectory_from_features


@dataclasses.dataclass(frozen=True)
class SequenceMotion:
    """One sequence at the model rate.

    features: (N, 263) float32 (N = model frames − 1), un-normalised, SI units.
    origin: the MotionOrigin removed from it (x, z metres, yaw radians; float64 scalars).
    root: (N, 3) float64 root pose per feature frame: world x, z (metres) and yaw (radians), the
    decoded trajectory (equal to the truth to rounding), which is what height maps are sampled at.
    """

    features: np.ndarray
    origin: MotionOrigin
    root: np.ndarray


def sequence_motion(joints: np.ndarray, src_fps: float, model_fps: float) -> SequenceMotion:
    """Features and root poses of world joints (T, 22, 3) captured at `src_fps`, at `model_fps`."""
    model_joints = resample(np.asarray(joints, np.float64), float(src_fps), float(model_fps))
    features, origin = features_from_joints(model_joints, float(model_fps))
    yaw, root3 = trajectory_from_features(features, origin, float(model_fps))
    root = np.stack([root3[:, 0], root3[:, 2], yaw], axis=-1).astype(np.float64)
    origin = MotionOrigin(x=float(origin.x), z=float(origin.z), yaw=float(origin.yaw))
    return SequenceMotion(features=features.astype(np.float32), origin=origin, root=root)


def window_starts(num_feature_frames: int, window: int, stride: int) -> np.ndarray:
    """Start frames (K,) int64 of the windows of one sequence (empty when it is shorter than a window)."""
    if num_feature_frames < window:
        return np.zeros((0,), np.int64)
    last = num_feature_frames - window
    starts = np.arange(0, last + 1, int(stride), dtype=np.int64)
    if starts[-1] != last:
        starts = np.append(starts, last)  # keep the tail of the sequence
    return starts


def window_index(lengths: list[int], window: int, stride: int) -> np.ndarray:
    """(M, 2) int64 rows (sequence index, start frame) over sequences with `lengths` feature frames."""
    rows = [np.stack([np.full(len(s), i, np.int64), s], axis=1)
            for i, n in enumerate(lengths) for s in [window_starts(int(n), window, stride)] if len(s)]
    return np.concatenate(rows) if rows else np.zeros((0, 2), np.int64)


def token_map_frames(start: int, tokens: int, frames_per_token: int) -> np.ndarray:
    """(tokens,) feature frames whose root pose gives token t's height map: start + max(4t − 1, 0)."""
    t = np.arange(int(tokens), dtype=np.int64)
    return int(start) + np.maximum(t * int(frames_per_token) - 1, 0)


def capture_frame_of(model_frame, src_fps: float, model_fps: float):
    """Capture-rate frame index (rounded down) of model frame(s) `model_frame`."""
    return np.floor(np.asarray(model_frame, np.float64) * float(src_fps) / float(model_fps) + 1e-9).astype(np.int64)


def model_frame_of(capture_frame, src_fps: float, model_fps: float):
    """Model-rate frame index (rounded to nearest) of capture frame(s) `capture_frame`."""
    return np.round(np.asarray(capture_frame, np.float64) * float(model_fps) / float(src_fps)).astype(np.int64)
