"""Pooling that matches torch: adaptive average pooling and masked mean pooling."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np


def adaptive_pool_matrix(in_size: int, out_size: int) -> np.ndarray:
    """(out, in) averaging matrix of torch's adaptive_avg_pool: bin i = [floor(i*n/m), ceil((i+1)*n/m))."""
    matrix = np.zeros((out_size, in_size), np.float64)
    for i in range(out_size):
        start = (i * in_size) // out_size
        end = -((-(i + 1) * in_size) // out_size)  # ceil without floats
        matrix[i, start:end] = 1.0 / (end - start)
    return matrix


def adaptive_avg_pool2d(x: jnp.ndarray, out_h: int, out_w: int) -> jnp.ndarray:
    """Channels-last (B, H, W, C) -> (B, out_h, out_w, C); bins may overlap (16 -> 7 does)."""
    rows = jnp.asarray(adaptive_pool_matrix(x.shape[1], out_h), x.dtype)
    cols = jnp.asarray(adaptive_pool_matrix(x.shape[2], out_w), x.dtype)
    # a rectangular bin's mean is the product of the two 1-D means, so pooling is separable
    y = jnp.einsum("oh,bhwc->bowc", rows, x, precision="highest")
    return jnp.einsum("pw,bowc->bopc", cols, y, precision="highest")


def masked_mean(features: jnp.ndarray, mask: jnp.ndarray) -> jnp.ndarray:
    """Mean over valid tokens: (B, L, D), (B, L) bool -> (B, D) (sentence-transformers' pooling)."""
    weights = mask.astype(features.dtype)[..., None]
    return (features * weights).sum(1) / jnp.maximum(weights.sum(1), 1e-9)


__all__ = ["adaptive_pool_matrix", "adaptive_avg_pool2d", "masked_mean"]
