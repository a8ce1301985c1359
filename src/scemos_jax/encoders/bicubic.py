"""Bicubic resizing that matches `torch.nn.functional.interpolate(mode="bicubic", align_corners=False)`.

`jax.image.resize` uses a different kernel and edge rule, so position-embedding interpolation would
drift from the reference. Torch's resize is separable, so we build one (out, in) weight matrix per
axis in float64 numpy (shapes are static under jit) and apply the two with einsum.

Two torch paths are reproduced:
- `antialias=False`: Keys' cubic with a = -0.75 on 4 taps, source coordinate
  `scale * (dst + 0.5) - 0.5` (not clamped), taps clamped to the border;
- `antialias=True`: the PIL-style filter with a = -0.5 whose support widens by the scale when
  down-sampling, weights renormalised per output pixel, taps cut (not clamped) at the border.
The scale is `in / out` when a size is given and `1 / scale_factor` when a scale factor is given
(torch's behaviour with `recompute_scale_factor=None`), which is what the DINOv2 offset relies on.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from scemos_jax.errors import ScemosError


def _cubic(x: np.ndarray, a: float) -> np.ndarray:
    """Keys' cubic convolution kernel at distances `x` (any shape)."""
    x = np.abs(x)
    near = ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0
    far = ((a * x - 5.0 * a) * x + 8.0 * a) * x - 4.0 * a
    return np.where(x <= 1.0, near, np.where(x < 2.0, far, 0.0))


def _axis_scale(in_size: int, out_size: int, scale_factor: float | None) -> float:
    """Torch's `area_pixel_compute_scale` for align_corners=False."""
    if scale_factor is not None and scale_factor > 0:
        return 1.0 / scale_factor
    return in_size / out_size


def bicubic_matrix(in_size: int, out_size: int, scale_factor: float | None = None, antialias: bool = False) -> np.ndarray:
    """Float64 (out_size, in_size) matrix M with `resized = M @ signal` along one axis."""
    if in_size < 1 or out_size < 1:
        raise ScemosError(f"bicubic resize needs positive sizes, got {in_size} -> {out_size}")
    scale = _axis_scale(in_size, out_size, scale_factor)
    matrix = np.zeros((out_size, in_size), np.float64)
    dst = np.arange(out_size, dtype=np.float64)
    if not antialias:
        src = scale * (dst + 0.5) - 0.5
        base = np.floor(src)
        t = src - base
        for tap in range(-1, 3):
            weight = _cubic(t - tap, -0.75)
            index = np.clip(base.astype(np.int64) + tap, 0, in_size - 1)
            np.add.at(matrix, (np.arange(out_size), index), weight)
        return matrix
    support = 2.0 * scale if scale >= 1.0 else 2.0
    inv_scale = 1.0 / scale if scale >= 1.0 else 1.0
    for i in range(out_size):
        center = scale * (i + 0.5)
        # torch truncates toward zero here (int64 cast), then clips to the signal
        lo = max(int(center - support + 0.5), 0)
        hi = min(int(center + support + 0.5), in_size)
        taps = np.arange(lo, hi)
        weight = _cubic((taps - center + 0.5) * inv_scale, -0.5)
        total = weight.sum()
        matrix[i, lo:hi] = weight / total if total != 0.0 else weight
    return matrix


def output_size(in_size: int, scale_factor: float) -> int:
    """Torch's output size for a scale factor: floor(in * scale)."""
    return int(math.floor(in_size * scale_factor))


def resize_bicubic(
    x: jnp.ndarray,
    size: tuple[int, int] | None = None,
    scale_factor: tuple[float, float] | None = None,
    antialias: bool = False,
) -> jnp.ndarray:
    """Resize channels-last images `x` (..., H, W, C) to (..., H', W', C) as torch's bicubic does.

    Exactly one of `size` (H', W') or `scale_factor` (sy, sx) must be given.
    """
    if (size is None) == (scale_factor is None):
        raise ScemosError("resize_bicubic needs exactly one of size or scale_factor")
    in_h, in_w = int(x.shape[-3]), int(x.shape[-2])
    if size is not None:
        out_h, out_w = int(size[0]), int(size[1])
        sy = sx = None
    else:
        sy, sx = float(scale_factor[0]), float(scale_factor[1])
        out_h, out_w = output_size(in_h, sy), output_size(in_w, sx)
    rows = jnp.asarray(bicubic_matrix(in_h, out_h, sy, antialias), x.dtype)
    cols = jnp.asarray(bicubic_matrix(in_w, out_w, sx, antialias), x.dtype)
    hp = "highest"
    y = jnp.einsum("oh,...hwc->...owc", rows, x, precision=hp)
    return jnp.einsum("pw,...owc->...opc", cols, y, precision=hp)
