"""Pre-LN transformer blocks with an optional key/value cache (collection "cache").

Cache modes of `SelfAttention`:
  None       plain attention over x with the given mask (training, the full forward)
  "prefill"  same, and store this call's keys/values at positions 0..S−1 of a cache of `cache_size`
  "step"     x is (B, 1, C): write its key/value at `write_pos`, attend over the whole cache
Masks are boolean (B, 1, S_q, S_k), True where a query may attend to a key.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp


def dot_product_attention(q: jax.Array, k: jax.Array, v: jax.Array, mask: jax.Array) -> jax.Array:
    """q (B,Sq,H,d), k/v (B,Sk,H,d), mask (B,1|H,Sq,Sk) bool -> (B,Sq,H,d); computed in float32."""
    scale = 1.0 / jnp.sqrt(jnp.asarray(q.shape[-1], jnp.float32))
    logits = jnp.einsum("bqhd,bkhd->bhqk", q.astype(jnp.float32), k.astype(jnp.float32)) * scale
    logits = jnp.where(mask, logits, jnp.finfo(jnp.float32).min)
    weights = jax.nn.softmax(logits, axis=-1)
    return jnp.einsum("bhqk,bkhd->bqhd", weights, v.astype(jnp.float32)).astype(q.dtype)


class SelfAttention(nn.Module):
    """Multi-head self-attention, (B, S, C) -> (B, S, C), with the cache modes described above."""

    num_heads: int
    dropout: float = 0.0

    @nn.compact
    def __call__(self, x: jax.Array, mask: jax.Array, train: bool = False, cache_mode: str | None = None,
                 write_pos: jax.Array | None = None, cache_size: int | None = None) -> jax.Array:
        b, s, c = x.shape
        head_dim = c // self.num_heads
        proj = lambda name: nn.DenseGeneral((self.num_heads, head_dim), name=name)(x)
        q, k, v = proj("query"), proj("key"), proj("value")
        if cache_mode == "prefill":
            shape = (b, cache_size, self.num_heads, head_dim)
            ck = self.variable("cache", "cached_key", jnp.zeros, shape, k.dtype)
            cv = self.variable("cache", "cached_value", jnp.zeros, shape, v.dtype)
            ck.value = jax.lax.dynamic_update_slice(ck.value, k, (0, 0, 0, 0))
            cv.value = jax.lax.dynamic_update_slice(cv.value, v, (0, 0, 0, 0))
        elif cache_mode == "step":
            ck = self.variable("cache", "cached_key", jnp.zeros, (b, cache_size, self.num_heads, head_dim), k.dtype)
            cv = self.variable("cache", "cached_value", jnp.zeros, (b, cache_size, self.num_heads, head_dim), v.dtype)
            ck.value = jax.lax.dynamic_update_slice(ck.value, k, (0, write_pos, 0, 0))
            cv.value = jax.lax.dynamic_update_slice(cv.value, v, (0, write_pos, 0, 0))
            k, v = ck.value, cv.value
        out = dot_product_attention(q, k, v, mask)
        out = nn.DenseGeneral(c, axis=(-2, -1), name="out")(out)
        return nn.Dropout(self.dropout, deterministic=not train)(out)


class TransformerBlock(nn.Module):
    """x + Attn(LN(x)); x + MLP(LN(x)) with a GELU MLP of width mlp_ratio · C."""

    num_heads: int
    mlp_ratio: int = 4
    dropout: float = 0.0

    @nn.compact
    def __call__(self, x: jax.Array, mask: jax.Array, train: bool = False, cache_mode: str | None = None,
                 write_pos: jax.Array | None = None, cache_size: int | None = None) -> jax.Array:
        c = x.shape[-1]
        x = x + SelfAttention(self.num_heads, self.dropout)(nn.LayerNorm()(x), mask, train, cache_mode,
                                                            write_pos, cache_size)
        h = nn.Dense(self.mlp_ratio * c)(nn.LayerNorm()(x))
        h = nn.Dense(c)(nn.gelu(h))
        return x + nn.Dropout(self.dropout, deterministic=not train)(h)
