"""Pre-LN transformer blocks with an optional key/value cache (collection "cache").

Cache modes of `SelfAttention`:
  None       plain attention over x with the given mask (training, the full forward)
  "prefill"  same, and store this call's keys/values at positions 0..S−1 of a cache of `cache_size`
  "step"     x is (B, 1, C): write its key/value at `write_pos`, attend over the whole cache
Masks are boolean (B, 1, S_q, S_k), True where a query may attend to a key. The cache is stored
head-major, (B, H, cache_size, d): the layout the attention products read, so a step does not
transpose the whole cache (which XLA otherwise does per layer and per token).
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp


def dot_product_attention(q: jax.Array, k: jax.Array, v: jax.Array, mask: jax.Array,
                          head_major_kv: bool = False) -> jax.Array:
    """q (B,Sq,H,d), k/v (B,Sk,H,d) -- or (B,H,Sk,d) with head_major_kv --, mask (B,1|H,Sq,Sk) bool
    -> (B,Sq,H,d); computed in float32."""
    kv = "bhkd" if head_major_kv else "bkhd"
    scale = 1.0 / jnp.sqrt(jnp.asarray(q.shape[-1], jnp.float32))
    logits = jnp.einsum(f"bqhd,{kv}->bhqk", q.astype(jnp.float32), k.astype(jnp.float32)) * scale
    logits = jnp.where(mask, logits, jnp.finfo(jnp.float32).min)
    weights = jax.nn.softmax(logits, axis=-1)
    return jnp.einsum(f"bhqk,{kv}->bqhd", weights, v.astype(jnp.float32)).astype(q.dtype)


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
        head_major = False
        if cache_mode in ("prefill", "step"):
            shape = (b, self.num_heads, cache_size, head_dim)
            ck = self.variable("cache", "cached_key", jnp.zeros, shape, k.dtype)
            cv = self.variable("cache", "cached_value", jnp.zeros, shape, v.dtype)
            at = (0, 0, 0 if cache_mode == "prefill" else write_pos, 0)
            ck.value = jax.lax.dynamic_update_slice(ck.value, k.transpose(0, 2, 1, 3), at)
            cv.value = jax.lax.dynamic_update_slice(cv.value, v.transpose(0, 2, 1, 3), at)
            if cache_mode == "step":
                k, v, head_major = ck.value, cv.value, True
        out = dot_product_attention(q, k, v, mask, head_major_kv=head_major)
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
