"""A small trainable CNN for BEV renders, trained with the planner (the offline default encoder).

(B, H, W, 3) uint8 RGB (224×224 by default) -> (B, 7·7, out_dim) patch features on a 7×7 grid.
Five stride-2 stages (224 -> 7), each a stride-2 3×3 conv then `blocks_per_stage` residual 3×3
convs, group norm and SiLU; any other input size is adaptively average-pooled to the 7×7 grid.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from scemos_jax.errors import ScemosError

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def _groups(channels: int) -> int:
    return 8 if channels % 8 == 0 else 1


def adaptive_avg_pool(x: jax.Array, out: int) -> jax.Array:
    """torch-style adaptive average pooling of (B, H, W, C) to (B, out, out, C) (bins floor/ceil)."""
    b, h, w, c = x.shape
    rows = []
    for i in range(out):
        r0, r1 = (i * h) // out, -(-((i + 1) * h) // out)
        cols = []
        for j in range(out):
            c0, c1 = (j * w) // out, -(-((j + 1) * w) // out)
            cols.append(x[:, r0:r1, c0:c1].mean(axis=(1, 2)))
        rows.append(jnp.stack(cols, axis=1))
    return jnp.stack(rows, axis=1)


class BevCNN(nn.Module):
    """BEV image encoder; `widths` are the channels of the five stages."""

    widths: tuple[int, ...] = (32, 64, 128, 256, 256)
    blocks_per_stage: int = 1
    out_dim: int = 256
    grid: int = 7

    @nn.compact
    def __call__(self, image: jax.Array) -> jax.Array:
        if image.ndim != 4 or image.shape[-1] != 3:
            raise ScemosError(f"BEV image must be (B, H, W, 3), got {tuple(image.shape)}")
        x = image.astype(jnp.float32)
        if jnp.issubdtype(image.dtype, jnp.integer):
            x = x / 255.0
        x = (x - jnp.asarray(IMAGENET_MEAN)) / jnp.asarray(IMAGENET_STD)
        for w in self.widths:
            x = nn.Conv(w, (3, 3), strides=(2, 2), padding="SAME")(x)
            x = nn.silu(nn.GroupNorm(_groups(w))(x))
            for _ in range(self.blocks_per_stage):
                h = nn.Conv(w, (3, 3), padding="SAME")(x)
                x = x + nn.silu(nn.GroupNorm(_groups(w))(h))
        if x.shape[1:3] != (self.grid, self.grid):
            x = adaptive_avg_pool(x, self.grid)
        x = nn.Dense(self.out_dim)(x)
        return x.reshape(x.shape[0], self.grid * self.grid, self.out_dim)
