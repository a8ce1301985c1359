"""The planner's goal head: where the instruction's span ends, read off the overhead BEV as a map.

The overhead view is centred on the body and turned heading-up (scene/overhead.py), so a place in the
image IS a body-frame position: pixel row 0 is ahead, column 0 is the body's left, and a pixel is
extent/size metres. The head scores every cell of a G×G grid over the image for "the span ends here"
and predicts an offset inside each cell; the goal is the best cell's centre plus its offset. Reading a
place off a map generalises to rooms the model never saw far better than regressing two numbers from
pooled features (a pooled vector has to learn the geometry of the view; a map gets it for free).

Layers: 3×3 convolutions over the image (stride 2 while the map is larger than `grid`), each followed
by a text FiLM (scale and shift per channel from the instruction's pooled features) and ReLU, so the
colour and class the text names decide which cells light up; two coordinate channels give the convs
the position in the view (the body stands at the centre). A 1×1 conv gives (score, offset ahead, offset
left) per cell; the remaining length (seconds) comes from the pooled features and the text.

Coordinates: goals are body-frame (left m, forward m, seconds), as `features/planner_samples.span_goal`.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from scemos_jax.errors import ScemosError


def goal_cell(goal_lf: jax.Array, grid: int, extent: float) -> tuple[jax.Array, jax.Array]:
    """Body-frame (left, forward) metres (B, 2) -> the cell index (B,) int32 (row-major, clipped to the
    view) and the offset from that cell's centre (B, 2) (ahead, left) in cell units (in [-0.5, 0.5]
    inside the view)."""
    half = extent / 2.0
    # row 0 is ahead (+forward), column 0 is the body's left (+left)
    u = jnp.stack([(half - goal_lf[:, 1]) / extent, (half - goal_lf[:, 0]) / extent], -1) * grid
    cell = jnp.clip(jnp.floor(u), 0, grid - 1)
    offset = u - (cell + 0.5)
    return (cell[:, 0] * grid + cell[:, 1]).astype(jnp.int32), offset


def cell_goal(cell: jax.Array, offset: jax.Array, grid: int, extent: float) -> jax.Array:
    """Inverse of `goal_cell`: cell (B,) and offset (B, 2) cell units -> (left, forward) metres (B, 2)."""
    rc = jnp.stack([cell // grid, cell % grid], -1).astype(jnp.float32) + 0.5 + offset
    forward = extent / 2.0 - rc[:, 0] * extent / grid
    left = extent / 2.0 - rc[:, 1] * extent / grid
    return jnp.stack([left, forward], -1)


def square_symmetry(view: jax.Array, goal_lf: jax.Array, k: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Row b of the (B, H, W, C) view turned or mirrored by symmetry k[b] of the square (0..7; 0 is the
    identity), with its body-frame goal (B, 2) (left, forward) moved the same way, so the goal stays on
    the pixel it was on. Bit 2 swaps rows and columns (left <-> forward), bit 0 reverses the rows
    (forward -> -forward), bit 1 the columns (left -> -left); 8 views of each training room for the
    goal head (the body stands at the centre, so every symmetry keeps the view a valid view)."""
    x = jnp.where((k & 4)[:, None, None, None] > 0, jnp.swapaxes(view, 1, 2), view)
    g = jnp.where((k & 4)[:, None] > 0, goal_lf[:, ::-1], goal_lf)
    x = jnp.where((k & 1)[:, None, None, None] > 0, x[:, ::-1], x)
    x = jnp.where((k & 2)[:, None, None, None] > 0, x[:, :, ::-1], x)
    sign = jnp.stack([jnp.where(k & 2, -1.0, 1.0), jnp.where(k & 1, -1.0, 1.0)], -1)
    return x, g * sign


class GoalLocator(nn.Module):
    """(B, H, W, C) view map + text (B, Lt, Dt) with mask -> {"logits" (B, G·G), "offset" (B, G·G, 2)
    cell units (ahead, left), "seconds" (B,)}."""

    widths: tuple[int, ...] = (32, 64, 64, 64)
    grid: int = 16

    @nn.compact
    def __call__(self, view: jax.Array, text: jax.Array, text_mask: jax.Array) -> dict:
        if view.ndim != 4:
            raise ScemosError(f"the goal head reads a (B, H, W, C) view map; got {tuple(view.shape)}")
        b, h, w, _ = view.shape
        if h != w:
            raise ScemosError(f"the goal head needs a square view; got {h}x{w}")
        m = text_mask.astype(jnp.float32)[..., None]
        t = (text.astype(jnp.float32) * m).sum(1) / jnp.maximum(m.sum(1), 1.0)
        coords = (jnp.arange(h, dtype=jnp.float32) + 0.5) / h * 2.0 - 1.0
        yx = jnp.stack(jnp.meshgrid(coords, coords, indexing="ij"), -1)
        x = jnp.concatenate([view.astype(jnp.float32), jnp.broadcast_to(yx, (b, h, w, 2))], -1)
        for width in self.widths:
            size = x.shape[1]
            stride = 2 if size > self.grid and size % 2 == 0 else 1
            x = nn.Conv(width, (3, 3), strides=(stride, stride), padding="SAME")(x)
            scale, shift = jnp.split(nn.Dense(2 * width, kernel_init=nn.initializers.zeros)(t), 2, -1)
            x = nn.relu(x * (1.0 + scale[:, None, None]) + shift[:, None, None])
        g = x.shape[1]
        out = nn.Conv(3, (1, 1))(x).reshape(b, g * g, 3)
        pooled = jnp.concatenate([x.mean((1, 2)), t], -1)
        seconds = nn.softplus(nn.Dense(1)(nn.relu(nn.Dense(64)(pooled))))[:, 0]
        return {"logits": out[..., 0], "offset": 0.5 * jnp.tanh(out[..., 1:]), "seconds": seconds}


def decode_goal(maps: dict, extent: float) -> jax.Array:
    """The head's maps -> (B, 3) goal (left m, forward m, seconds): the best cell, its offset."""
    n = maps["logits"].shape[1]
    grid = int(round(n ** 0.5))
    cell = jnp.argmax(maps["logits"], -1)
    offset = jnp.take_along_axis(maps["offset"], cell[:, None, None], axis=1)[:, 0]
    return jnp.concatenate([cell_goal(cell, offset, grid, extent), maps["seconds"][:, None]], -1)
