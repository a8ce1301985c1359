"""The motion–text evaluator used for FID and diversity (trained on the training split only).

Motion encoder: Dense(263 -> width) + sinusoidal positions, `num_layers` pre-LN transformer blocks
with the padding mask, mean over valid frames, Dense(embed_dim), L2 normalisation.
Text projection: mean of the frozen text features over their mask, a 2-layer MLP, L2 normalisation.
Trained with a symmetric InfoNCE loss at temperature τ (learned as log(1/τ) when `learn_temperature`).
"""

from __future__ import annotations

import math

import flax.linen as nn
import jax
import jax.numpy as jnp

from scemos_jax.errors import ScemosError
from scemos_jax.models.attention import TransformerBlock
from scemos_jax.motion.layout import FEATURE_DIM


def sinusoidal_positions(length: int, dim: int) -> jax.Array:
    """Transformer sine/cosine position codes, (length, dim)."""
    pos = jnp.arange(length, dtype=jnp.float32)[:, None]
    freq = jnp.exp(-math.log(10000.0) * jnp.arange(0, dim, 2, dtype=jnp.float32) / dim)
    pe = jnp.zeros((length, dim), jnp.float32)
    pe = pe.at[:, 0::2].set(jnp.sin(pos * freq))
    return pe.at[:, 1::2].set(jnp.cos(pos * freq[: dim // 2]))


def _normalise(x: jax.Array) -> jax.Array:
    return x / jnp.maximum(jnp.linalg.norm(x, axis=-1, keepdims=True), 1e-6)


def masked_mean(x: jax.Array, mask: jax.Array) -> jax.Array:
    """Mean of (B, T, C) over the T entries where mask (B, T) is true -> (B, C)."""
    w = mask.astype(x.dtype)[..., None]
    return (x * w).sum(1) / jnp.maximum(w.sum(1), 1.0)


class MotionEvaluator(nn.Module):
    """Contrastive motion and text embeddings (both (B, embed_dim), unit norm)."""

    input_dim: int = FEATURE_DIM
    width: int = 256
    num_layers: int = 4
    num_heads: int = 4
    embed_dim: int = 256
    dropout: float = 0.1
    temperature: float = 0.07
    learn_temperature: bool = True

    def setup(self):
        self.motion_in = nn.Dense(self.width)
        self.blocks = [TransformerBlock(self.num_heads, 4, self.dropout) for _ in range(self.num_layers)]
        self.motion_norm = nn.LayerNorm()
        self.motion_out = nn.Dense(self.embed_dim)
        self.text_hidden = nn.Dense(self.width)
        self.text_out = nn.Dense(self.embed_dim)
        if self.learn_temperature:
            self.log_scale = self.param("log_scale", nn.initializers.constant(math.log(1.0 / self.temperature)), ())

    def encode_motion(self, motion: jax.Array, mask: jax.Array | None = None, train: bool = False) -> jax.Array:
        """motion (B, T, 263), mask (B, T) -> (B, embed_dim) unit vectors."""
        if motion.ndim != 3 or motion.shape[-1] != self.input_dim:
            raise ScemosError(f"motion must be (B, T, {self.input_dim}), got {tuple(motion.shape)}")
        b, t, _ = motion.shape
        mask = jnp.ones((b, t), bool) if mask is None else mask.astype(bool)
        h = self.motion_in(motion) + sinusoidal_positions(t, self.width)
        attn_mask = (mask[:, None, :] & jnp.ones((b, t, 1), bool))[:, None]
        for block in self.blocks:
            h = block(h, attn_mask, train)
        return _normalise(self.motion_out(masked_mean(self.motion_norm(h), mask)))

    def encode_text(self, text: jax.Array, text_mask: jax.Array) -> jax.Array:
        """Frozen text features (B, Lt, Dt) with mask (B, Lt) -> (B, embed_dim) unit vectors."""
        pooled = masked_mean(text.astype(jnp.float32), text_mask)
        return _normalise(self.text_out(nn.gelu(self.text_hidden(pooled))))

    def logit_scale(self) -> jax.Array:
        """1/τ (learned or fixed)."""
        return jnp.exp(self.log_scale) if self.learn_temperature else jnp.asarray(1.0 / self.temperature)

    def __call__(self, motion: jax.Array, mask: jax.Array | None, text: jax.Array, text_mask: jax.Array,
                 train: bool = False) -> tuple[jax.Array, jax.Array, jax.Array]:
        """-> (motion embeddings (B, E), text embeddings (B, E), logit scale 1/τ)."""
        return self.encode_motion(motion, mask, train), self.encode_text(text, text_mask), self.logit_scale()
