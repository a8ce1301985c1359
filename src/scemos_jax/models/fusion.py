"""How the decoder's token features take in the per-token scene (config key `scene.fusion`).

Every fusion maps token features h (B, n, C) and the token's own scene encoding to (B, n, C); it
never mixes tokens, so the decoder stays causal.
  concat           h' = W [h ; s]                      s: vector (B, n, S)
  film             h' = h · (1 + γ(s)) + β(s)          s: vector (B, n, S); γ, β start at 0
  cross_attention  h' = h + Attn(LN(h), cells)         cells (B, n, M, Cs): each token attends to
                                                       the M cells of its own map
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from scemos_jax.errors import ScemosError

FUSIONS = ("concat", "film", "cross_attention")


def scene_form(fusion: str) -> str:
    """The scene encoding form ("vector" or "cells") that a fusion consumes."""
    if fusion not in FUSIONS:
        raise ScemosError(f"unknown scene.fusion {fusion!r}; choose one of {list(FUSIONS)}")
    return "cells" if fusion == "cross_attention" else "vector"


class ConcatFusion(nn.Module):
    """Join the scene vector to each token's channels and project back to C."""

    @nn.compact
    def __call__(self, h: jax.Array, s: jax.Array) -> jax.Array:
        return nn.Dense(h.shape[-1])(jnp.concatenate([h, s.astype(h.dtype)], axis=-1))


class FiLMFusion(nn.Module):
    """Per-token scale and shift from the scene vector (zero-initialised, so it starts as identity)."""

    @nn.compact
    def __call__(self, h: jax.Array, s: jax.Array) -> jax.Array:
        gb = nn.Dense(2 * h.shape[-1], kernel_init=nn.initializers.zeros)(s.astype(h.dtype))
        gamma, beta = jnp.split(gb, 2, axis=-1)
        return h * (1.0 + gamma) + beta


class CrossAttentionFusion(nn.Module):
    """Token features attend to the cells of their own map (one query per token)."""

    num_heads: int = 4

    @nn.compact
    def __call__(self, h: jax.Array, cells: jax.Array) -> jax.Array:
        b, n, c = h.shape
        q = nn.LayerNorm()(h).reshape(b * n, 1, c)
        kv = nn.LayerNorm()(cells.astype(h.dtype)).reshape(b * n, cells.shape[2], cells.shape[3])
        heads = self.num_heads if c % self.num_heads == 0 else 1
        out = nn.MultiHeadDotProductAttention(num_heads=heads, qkv_features=c, out_features=c)(q, kv)
        return h + out.reshape(b, n, c)


class SceneFusion(nn.Module):
    """Dispatch on `fusion`; the identity when the scene encoding is None (scene.repr = none)."""

    fusion: str = "concat"
    num_heads: int = 4

    @nn.compact
    def __call__(self, h: jax.Array, scene_code: jax.Array | None) -> jax.Array:
        scene_form(self.fusion)
        if scene_code is None:
            return h
        if self.fusion == "concat":
            return ConcatFusion()(h, scene_code)
        if self.fusion == "film":
            return FiLMFusion()(h, scene_code)
        return CrossAttentionFusion(self.num_heads)(h, scene_code)
