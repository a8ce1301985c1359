"""The decoder's side of the loop as pure, jit-able functions over a small state pytree.

State `dec` per motion: the W-token window of codes and maps, the next write position `pos`, and the
streaming decoder's cache (`models.tokenizer.decode_stream`: each causal conv's last inputs).
While every motion's window still has room (pos < W for all rows), token t is decoded by streaming:
one token's work, equal to decoding the window. Once any window is full it slides by one per token
(each token keeps W − 1 tokens of history, as in training), which streaming cannot express, so from
then on the whole window is decoded per token (pos only grows within a run, so this switch happens
once). Rows that do not emit (ended, or sampled END) keep their state.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from scemos_jax.models.tokenizer import MotionVQVAE, decode_stream


def initial_state(vq: MotionVQVAE, vq_vars: Any, batch: int, window: int, grid: int, uses_maps: bool) -> dict:
    """Empty windows and a fresh (zero) streaming cache for `batch` motions."""
    codes = jnp.zeros((batch, window), jnp.int32)
    maps = jnp.zeros((batch, window, grid, grid), jnp.float32)
    scene = maps[:, :1] if uses_maps else None
    _, stream = jax.eval_shape(lambda: decode_stream(vq, vq_vars, codes[:, :1], scene))
    zeros = jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), stream)
    return {"codes": codes, "maps": maps, "pos": jnp.zeros((batch,), jnp.int32), "stream": zeros}


def _rows_where(keep: jax.Array, new: Any, old: Any) -> Any:
    return jax.tree_util.tree_map(lambda n, o: jnp.where(keep.reshape((-1,) + (1,) * (n.ndim - 1)), n, o), new, old)


def decode_next(vq: MotionVQVAE, vq_vars: Any, dec: dict, code: jax.Array, new_map: jax.Array, emit: jax.Array,
                window: int, uses_maps: bool, no_stream: bool = False) -> tuple[jax.Array, dict]:
    """Write (code (B,), map (B, g, g)) where emit (B,) and decode its frames -> ((B, 4, 263), new dec).
    no_stream (static): always decode the whole window (the same frames; for timing comparisons)."""
    fpt = vq.frames_per_token
    pos = dec["pos"]
    slide = emit & (pos >= window)
    codes = jnp.where(slide[:, None], jnp.roll(dec["codes"], -1, axis=1), dec["codes"])
    maps = jnp.where(slide[:, None, None, None], jnp.roll(dec["maps"], -1, axis=1), dec["maps"])
    p = jnp.minimum(pos, window - 1)
    rows = jnp.arange(codes.shape[0])
    codes = codes.at[rows, p].set(jnp.where(emit, code, codes[rows, p]))
    maps = maps.at[rows, p].set(jnp.where(emit[:, None, None], new_map, maps[rows, p]))

    def by_window(stream):
        out = vq.apply(vq_vars, codes, maps if uses_maps else None, method=MotionVQVAE.decode)
        idx = p[:, None] * fpt + jnp.arange(fpt)[None]
        return jnp.take_along_axis(out, idx[:, :, None], axis=1), stream

    def by_stream(stream):
        scene = new_map[:, None] if uses_maps else None
        frames, new = decode_stream(vq, vq_vars, code[:, None], scene, stream)
        return frames, _rows_where(emit, new, stream)

    if no_stream:
        frames, stream = by_window(dec["stream"])
    else:
        frames, stream = jax.lax.cond(jnp.any(pos >= window), by_window, by_stream, dec["stream"])
    return frames, {"codes": codes, "maps": maps, "pos": pos + emit, "stream": stream}
