"""Smooth 1D profiles used by every procedural motion: minimum-jerk blends and wrapped angles."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from scemos_jax.rotations import wrap_angle


def min_jerk(s) -> np.ndarray:
    """Minimum-jerk blend 10 s^3 - 15 s^4 + 6 s^5 of s clipped to [0, 1] (zero velocity and acceleration at both ends)."""
    s = np.clip(np.asarray(s, np.float64), 0.0, 1.0)
    return s ** 3 * (10.0 + s * (-15.0 + 6.0 * s))


def glide(s) -> np.ndarray:
    """0 -> 1 blend of s clipped to [0, 1] whose speed 1 - (2s-1)^4 stays near its peak through
    the middle (peak 1.25 x mean, like a swinging foot) and is zero at both ends."""
    x = 2.0 * np.clip(np.asarray(s, np.float64), 0.0, 1.0) - 1.0
    return (5.0 * x - x ** 5 + 4.0) / 8.0


def ramp(n: int, start: float = 0.0, end: float = 1.0) -> np.ndarray:
    """(n,) phases in (0, 1]: frames 1..n of an n-frame transition (frame 0 is the previous state)."""
    return np.arange(1, n + 1, dtype=np.float64) / max(n, 1) * (end - start) + start


def window(s, a: float, b: float) -> np.ndarray:
    """Phase s remapped so that [a, b] -> [0, 1], clipped: a sub-interval of a transition."""
    return np.clip((np.asarray(s, np.float64) - a) / (b - a), 0.0, 1.0)


def nearest_angle(angle: float, reference: float) -> float:
    """`angle` shifted by a multiple of 2 pi to lie in (reference - pi, reference + pi] (keeps yaw
    unwrapped; a half turn goes the positive way)."""
    return float(reference - wrap_angle(float(reference) - float(angle)))


def smooth(x: np.ndarray, sigma_frames: float) -> np.ndarray:
    """Gaussian smoothing along axis 0 with edge values held (no drift at the ends)."""
    if sigma_frames <= 0:
        return np.asarray(x, np.float64)
    return ndimage.gaussian_filter1d(np.asarray(x, np.float64), sigma_frames, axis=0, mode="nearest")


def frames(seconds: float, fps: float) -> int:
    """Number of frames (at least 1) that a duration in seconds covers."""
    return max(1, int(round(seconds * fps)))
