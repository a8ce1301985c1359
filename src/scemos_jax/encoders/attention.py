"""Multi-head dot-product attention shared by the BERT, T5 and DINOv2 encoders."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def dot_product_attention(
    q: jnp.ndarray,
    k: jnp.ndarray,
    v: jnp.ndarray,
    key_mask: jnp.ndarray | None = None,
    bias: jnp.ndarray | None = None,
    scale: float = 1.0,
    precision: str = "highest",
) -> jnp.ndarray:
    """Softmax attention.

    q, k, v: (B, L, H, Dh); key_mask: (B, L) bool, True where a key may be attended; bias:
    broadcastable to (B, H, Lq, Lk) (T5's relative position bias). Returns (B, Lq, H, Dh).
    """
    scores = jnp.einsum("bqhd,bkhd->bhqk", q, k, precision=precision) * scale
    if bias is not None:
        scores = scores + bias
    if key_mask is not None:
        # the reference adds the dtype's minimum; where() gives the same softmax without overflow
        scores = jnp.where(key_mask[:, None, None, :], scores, jnp.finfo(scores.dtype).min)
    weights = jax.nn.softmax(scores.astype(jnp.float32), axis=-1).astype(v.dtype)
    return jnp.einsum("bhqk,bkhd->bqhd", weights, v, precision=precision)
