"""Token sampling from planner logits: greedy, temperature, top-k, classifier-free guidance.

Logits are (B, K+1) float32 over the K codes and END (id K). Everything here is jit-able; `top_k`
and `greedy` are static (they change the compiled program), the temperature and scale are data.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from scemos_jax.errors import ScemosError
from scemos_jax.models.planner import guided_logits

NEG_INF = -1e30  # a finite "minus infinity": softmax of a row that keeps one entry stays defined


@dataclasses.dataclass(frozen=True)
class Sampling:
    """How tokens are drawn. temperature 0 (or greedy=True) is argmax; top_k 0 keeps every class;
    cfg_scale 1 uses the conditional branch alone (the unconditional branch is not run)."""

    temperature: float = 1.0
    top_k: int = 0
    cfg_scale: float = 1.0
    greedy: bool = False

    def __post_init__(self):
        if not self.temperature >= 0:
            raise ScemosError(f"temperature must be >= 0, got {self.temperature}")
        if int(self.top_k) < 0:
            raise ScemosError(f"top_k must be >= 0 (0 keeps every token), got {self.top_k}")
        if not jnp.isfinite(self.cfg_scale):
            raise ScemosError(f"cfg_scale must be finite, got {self.cfg_scale}")

    @property
    def is_greedy(self) -> bool:
        return bool(self.greedy) or self.temperature == 0

    @property
    def guided(self) -> bool:
        """True when the unconditional branch is needed (scale != 1)."""
        return float(self.cfg_scale) != 1.0


def combine_branches(logits: jax.Array, batch: int, scale: jax.Array | float, guided: bool) -> jax.Array:
    """(2B, V) [cond rows; uncond rows] -> guided (B, V); with guided=False the input is (B, V) cond."""
    if not guided:
        return logits
    return guided_logits(logits[:batch], logits[batch:], scale)


def mask_end(logits: jax.Array, end_id: int, allow_end: jax.Array) -> jax.Array:
    """Forbid END where allow_end (B,) is False."""
    forbid = ~allow_end.astype(bool)
    return logits.at[:, end_id].set(jnp.where(forbid, NEG_INF, logits[:, end_id]))


def top_k_filter(logits: jax.Array, k: int) -> jax.Array:
    """Keep the k largest logits per row (ties at the k-th value are kept), the rest NEG_INF."""
    if k <= 0 or k >= logits.shape[-1]:
        return logits
    kth = jax.lax.top_k(logits, k)[0][:, -1:]
    return jnp.where(logits < kth, NEG_INF, logits)


def sample_tokens(logits: jax.Array, key: jax.Array, temperature: jax.Array | float, top_k: int,
                  greedy: bool) -> jax.Array:
    """(B, V) logits -> (B,) int32 token ids. top_k and greedy are static."""
    if greedy:
        return jnp.argmax(logits, axis=-1).astype(jnp.int32)
    scaled = top_k_filter(logits, top_k) / jnp.maximum(jnp.asarray(temperature, jnp.float32), 1e-6)
    return jax.random.categorical(key, scaled, axis=-1).astype(jnp.int32)
