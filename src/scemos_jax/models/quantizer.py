"""EMA vector quantiser with dead-code reset (the tokenizer's codebook).

The codebook and its EMA statistics live in the variable collection "codebook":
  codebook      (K, D)  the codes used for lookup
  embed_sum     (K, D)  EMA of the sum of encoder outputs assigned to each code
  cluster_size  (K,)    EMA of the (mask-weighted) number of assignments per code
They change only when the module is applied with `train=True` and `mutable=["codebook"]`; the
reset needs the rng stream "reset". One update, given encoder outputs x (N, D) with weights w (N,)
and assignments a (N,):
  n_k   = Σ_i w_i [a_i = k],     s_k = Σ_i w_i [a_i = k] x_i
  c_k  <- γ c_k + (1 − γ) n_k,   S_k <- γ S_k + (1 − γ) s_k            (γ = decay)
  ĉ_k   = (c_k + ε) / (Σc + K ε) · Σc                                   (Laplace smoothing)
  e_k   = S_k / ĉ_k
  dead codes (c_k < f · Σc / K): e_k = x_{r_k} (a random encoder output), c_k = Σc / K, S_k = c_k e_k
A code is dead when its EMA usage is below the fraction f (`dead_fraction`) of the uniform share
Σc / K (≈ tokens per batch / K), so the rule means the same at any batch size: a rare code that
is still chosen now and then (a sit-down transition) keeps its place, one never chosen is re-seeded
after about ln(1/f) / (1 − γ) steps. The counts start at 0, so every code the first batch leaves
unused is seeded from it. A re-seeded code starts with the uniform share.
"""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp


def nearest_codes(x: jax.Array, codebook: jax.Array) -> jax.Array:
    """Index of the nearest code (squared Euclidean) for each row. x (N, D), codebook (K, D) -> (N,) int32."""
    d2 = (jnp.sum(x * x, axis=-1, keepdims=True) - 2.0 * x @ codebook.T
          + jnp.sum(codebook * codebook, axis=-1)[None, :])
    return jnp.argmin(d2, axis=-1).astype(jnp.int32)


def sample_reset_indices(rng: jax.Array, weights: jax.Array, num_codes: int) -> jax.Array:
    """Draw `num_codes` row indices among the valid (weight > 0) encoder outputs, with replacement. -> (K,) int32."""
    valid = (weights > 0).astype(jnp.float32)
    logits = jnp.where(valid > 0, 0.0, -jnp.inf)
    return jax.random.categorical(rng, logits, shape=(num_codes,)).astype(jnp.int32)


def ema_codebook_update(state: dict[str, jax.Array], x: jax.Array, weights: jax.Array,
                        assign: jax.Array, reset_idx: jax.Array, decay: float, epsilon: float,
                        dead_fraction: float) -> dict[str, jax.Array]:
    """One EMA step with Laplace smoothing and dead-code reset (formulas in the module docstring).

    state: {"codebook" (K,D), "embed_sum" (K,D), "cluster_size" (K,)}; x (N, D) encoder outputs;
    weights (N,) in [0, 1]; assign (N,) int codes; reset_idx (K,) rows of x used for dead codes.
    """
    num_codes = state["codebook"].shape[0]
    onehot = jax.nn.one_hot(assign, num_codes, dtype=jnp.float32) * weights[:, None]
    counts = onehot.sum(axis=0)
    sums = onehot.T @ x.astype(jnp.float32)
    cluster_size = decay * state["cluster_size"] + (1.0 - decay) * counts
    embed_sum = decay * state["embed_sum"] + (1.0 - decay) * sums
    total = cluster_size.sum()
    smoothed = (cluster_size + epsilon) / (total + num_codes * epsilon) * total
    codebook = embed_sum / smoothed[:, None]
    share = total / num_codes
    dead = cluster_size < dead_fraction * share
    fresh = x.astype(jnp.float32)[reset_idx]
    return {
        "codebook": jnp.where(dead[:, None], fresh, codebook),
        "embed_sum": jnp.where(dead[:, None], fresh * share, embed_sum),
        "cluster_size": jnp.where(dead, share, cluster_size),
    }


def code_statistics(assign: jax.Array, weights: jax.Array, num_codes: int) -> dict[str, jax.Array]:
    """Perplexity (exp of the entropy of code use, in codes) and usage (fraction of codes used) of a batch."""
    counts = (jax.nn.one_hot(assign, num_codes, dtype=jnp.float32) * weights[:, None]).sum(axis=0)
    p = counts / jnp.maximum(counts.sum(), 1e-8)
    entropy = -jnp.sum(jnp.where(p > 0, p * jnp.log(jnp.where(p > 0, p, 1.0)), 0.0))
    return {"perplexity": jnp.exp(entropy), "usage": jnp.mean((counts > 0).astype(jnp.float32))}


class VectorQuantizer(nn.Module):
    """Nearest-neighbour quantiser of (B, N, D) latents against K codes, straight-through gradients.

    Returns (z_q_st (B,N,D), indices (B,N) int32, aux) with aux = {"commit_loss": mean ‖z − sg[z_q]‖²
    over valid entries and dims (unweighted: the loss applies β), "perplexity", "usage"}.
    """

    codebook_size: int = 1024
    code_dim: int = 512
    decay: float = 0.99
    epsilon: float = 1e-5
    dead_fraction: float = 0.02

    def setup(self):
        init_codes = lambda: jax.random.normal(self.make_rng("params"), (self.codebook_size, self.code_dim))
        self.codebook = self.variable("codebook", "codebook", init_codes)
        self.embed_sum = self.variable("codebook", "embed_sum", lambda: jnp.zeros_like(self.codebook.value))
        self.cluster_size = self.variable("codebook", "cluster_size",
                                          lambda: jnp.zeros((self.codebook_size,), jnp.float32))

    def lookup(self, indices: jax.Array) -> jax.Array:
        """Codes for integer indices (...,) -> (..., D)."""
        return jnp.take(self.codebook.value, indices, axis=0)

    def __call__(self, z: jax.Array, mask: jax.Array | None = None,
                 train: bool = False) -> tuple[jax.Array, jax.Array, dict[str, Any]]:
        b, n, d = z.shape
        flat = z.reshape(b * n, d).astype(jnp.float32)
        weights = jnp.ones((b * n,), jnp.float32) if mask is None else mask.reshape(b * n).astype(jnp.float32)
        codebook = self.codebook.value
        assign = nearest_codes(jax.lax.stop_gradient(flat), codebook)
        z_q = jnp.take(codebook, assign, axis=0).reshape(b, n, d)
        sq = jnp.square(z.astype(jnp.float32) - jax.lax.stop_gradient(z_q)).mean(axis=-1).reshape(-1)
        commit = jnp.sum(sq * weights) / jnp.maximum(weights.sum(), 1.0)
        aux = {"commit_loss": commit, **code_statistics(assign, weights, self.codebook_size)}
        if train and self.is_mutable_collection("codebook") and not self.is_initializing():
            reset_idx = sample_reset_indices(self.make_rng("reset"), weights, self.codebook_size)
            new = ema_codebook_update(
                {"codebook": codebook, "embed_sum": self.embed_sum.value,
                 "cluster_size": self.cluster_size.value},
                jax.lax.stop_gradient(flat), weights, assign, reset_idx,
                self.decay, self.epsilon, self.dead_fraction)
            self.codebook.value = new["codebook"]
            self.embed_sum.value = new["embed_sum"]
            self.cluster_size.value = new["cluster_size"]
        z_st = z + jax.lax.stop_gradient(z_q.astype(z.dtype) - z)
        return z_st, assign.reshape(b, n), aux
