"""The global motion planner: a causal transformer over motion tokens with a condition prefix.

Vocabulary (input ids): codes 0..K−1, END = K, PAD = K+1, BOS = K+2 (so K+3 input ids); the head
predicts K+1 classes (codes and END). Sequences start at position 0 (BOS or context codes) and are
right-padded with PAD; logits at position i predict the token after input i.

Sequence = [text tokens (Lt) | BEV patches (49) | (goal, 1) | motion tokens (L)]. The prefix
attends within itself (padded text entries masked out); motion token i attends to the whole valid
prefix and to motion tokens <= i. Each motion token's input = token embedding + learned position
embedding + Dense([text pooled over its mask ; BEV pooled]). Classifier-free guidance: `drop_text` /
`drop_bev` (B,) bool replace a sample's projected text by one learned null token (mask [1, 0, ...])
and its BEV patches (and the goal) by learned null embeddings.

Goal head (`predict_goal=True`, models/goal_locator.py): where the span ends in the body frame of the
chunk start (left, forward metres) and its remaining length (seconds), read off the overhead BEV as
a map of cells (`goal_maps`, trained by the planner loss; `locate` decodes it).
Goal input (`goal_input=True`): a body-frame (left, forward) goal `goal_xz` (B, 2) enters as one extra
prefix token. Training feeds the true span end; generation feeds the goal head's estimate (or, for
the oracle reference row, the true target), re-estimated at every BEV re-capture.
"""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from scemos_jax.models.bev_cnn import BevCNN
from scemos_jax.errors import ScemosError
from scemos_jax.models.attention import TransformerBlock
from scemos_jax.models.goal_locator import GoalLocator, decode_goal

BEV_ENCODERS = ("features", "cnn")


def special_ids(codebook_size: int) -> dict[str, int]:
    """The non-code token ids: {"end": K, "pad": K+1, "bos": K+2}."""
    return {"end": codebook_size, "pad": codebook_size + 1, "bos": codebook_size + 2}


def guided_logits(cond: jax.Array, uncond: jax.Array, scale: float | jax.Array) -> jax.Array:
    """Classifier-free guidance: uncond + s · (cond − uncond)."""
    return uncond + scale * (cond - uncond)


class DecodeCursor(nn.Module):
    """The planner's per-sequence decoding state in "cache": pooled condition, step index, key validity.

    Returns the current (cond (B, C), index () int32, key_valid (B, P + max_len) bool); arguments
    that are not None are written first.
    """

    @nn.compact
    def __call__(self, cond=None, index=None, key_valid=None):
        vc = self.variable("cache", "cond", lambda: cond)
        vi = self.variable("cache", "index", lambda: jnp.zeros((), jnp.int32))
        vk = self.variable("cache", "key_valid", lambda: key_valid)
        for var, new in ((vc, cond), (vi, index), (vk, key_valid)):
            if new is not None:
                var.value = new
        return vc.value, vi.value, vk.value


class MotionPlanner(nn.Module):
    """Prefix-conditioned causal transformer; every hyper-parameter is a field (docs/models.md)."""

    codebook_size: int = 1024
    width: int = 512
    num_layers: int = 8
    num_heads: int = 8
    mlp_ratio: int = 4
    dropout: float = 0.1
    max_len: int = 128                  # motion positions (context + span + END)
    num_bev_tokens: int = 49
    bev_encoder: str = "features"       # features: (B, 49, Db) input; cnn: (B, H, W, 3) images
    bev_cnn_widths: tuple[int, ...] = (32, 64, 128, 256, 256)
    bev_cnn_dim: int = 256
    goal_input: bool = False            # a body-frame goal (left, forward) as an extra prefix token
    predict_goal: bool = False          # the goal head (off: checkpoints without it load)
    bev_extent: float = 8.0             # metres across the overhead view (the goal head's scale)
    goal_grid: int = 16                 # the goal head's cells per side
    goal_widths: tuple[int, ...] = (32, 64, 64, 64)

    def setup(self):
        if self.bev_encoder not in BEV_ENCODERS:
            raise ScemosError(f"unknown bev_encoder {self.bev_encoder!r}; choose one of {list(BEV_ENCODERS)}")
        if self.width % self.num_heads:
            raise ScemosError(f"planner width {self.width} is not divisible by num_heads {self.num_heads}")
        init = nn.initializers.normal(0.02)
        if self.bev_encoder == "cnn":
            self.bev_cnn = BevCNN(tuple(self.bev_cnn_widths), out_dim=self.bev_cnn_dim)
        self.text_proj = nn.Dense(self.width)
        self.bev_proj = nn.Dense(self.width)
        self.null_text = self.param("null_text", init, (self.width,))
        self.null_bev = self.param("null_bev", init, (self.num_bev_tokens, self.width))
        self.segment_embed = self.param("segment_embed", init, (2, self.width))
        self.bev_pos = self.param("bev_pos", init, (self.num_bev_tokens, self.width))
        self.token_embed = nn.Embed(self.codebook_size + 3, self.width, embedding_init=init)
        self.pos_embed = self.param("pos_embed", init, (self.max_len, self.width))
        self.cond_proj = nn.Dense(self.width)
        self.blocks = [TransformerBlock(self.num_heads, self.mlp_ratio, self.dropout)
                       for _ in range(self.num_layers)]
        self.final_norm = nn.LayerNorm()
        self.head = nn.Dense(self.codebook_size + 1)
        if self.predict_goal:
            self.goal_head = GoalLocator(tuple(self.goal_widths), int(self.goal_grid))
        if self.goal_input:
            self.goal_proj = nn.Dense(self.width)
            self.null_goal = self.param("null_goal", init, (self.width,))
            self.goal_segment = self.param("goal_segment", init, (self.width,))
        self.cursor = DecodeCursor()

    @property
    def ids(self) -> dict[str, int]:
        return special_ids(self.codebook_size)

    def _conditions(self, text, text_mask, bev, drop_text, drop_bev, goal_xz=None):
        """-> prefix (B, P, C), prefix_valid (B, P) bool, pooled condition (B, C)."""
        b = text.shape[0]
        if self.goal_input and (goal_xz is None or tuple(goal_xz.shape) != (b, 2)):
            raise ScemosError(f"a planner with a goal input (model.goal_input) needs goal_xz (B, 2) body-frame metres; "
                              f"got {None if goal_xz is None else tuple(goal_xz.shape)}")
        if text.ndim != 3 or text_mask.shape != text.shape[:2]:
            raise ScemosError(f"text must be (B, Lt, Dt) with mask (B, Lt); got {text.shape}, {text_mask.shape}")
        feats = self.bev_cnn(bev) if self.bev_encoder == "cnn" else bev
        if feats.ndim != 3 or feats.shape[1] != self.num_bev_tokens:
            raise ScemosError(f"BEV features must be (B, {self.num_bev_tokens}, D); got {tuple(feats.shape)}")
        drop_text = jnp.zeros((b,), bool) if drop_text is None else jnp.asarray(drop_text, bool)
        drop_bev = jnp.zeros((b,), bool) if drop_bev is None else jnp.asarray(drop_bev, bool)
        t = self.text_proj(text.astype(jnp.float32))
        lt = t.shape[1]
        null_t = jnp.zeros_like(t).at[:, 0].set(self.null_text)
        t = jnp.where(drop_text[:, None, None], null_t, t)
        t_valid = jnp.where(drop_text[:, None], jnp.arange(lt)[None] == 0, text_mask.astype(bool))
        v = self.bev_proj(feats.astype(jnp.float32))
        v = jnp.where(drop_bev[:, None, None], self.null_bev[None], v)
        w = t_valid.astype(jnp.float32)[..., None]
        t_pool = (t * w).sum(1) / jnp.maximum(w.sum(1), 1.0)
        cond = self.cond_proj(jnp.concatenate([t_pool, v.mean(1)], axis=-1))
        parts = [t + self.segment_embed[0], v + self.bev_pos + self.segment_embed[1]]
        if self.goal_input:  # the goal is scene knowledge: it is dropped with the BEV
            g = self.goal_proj(jnp.asarray(goal_xz, jnp.float32))
            g = jnp.where(drop_bev[:, None], self.null_goal[None], g)
            parts.append((g + self.goal_segment)[:, None])
        prefix = jnp.concatenate(parts, axis=1)
        valid = jnp.concatenate([t_valid, jnp.ones((b, prefix.shape[1] - lt), bool)], axis=1)
        return prefix, valid, cond

    def _embed(self, tokens: jax.Array, positions: jax.Array, cond: jax.Array) -> jax.Array:
        return self.token_embed(tokens) + jnp.take(self.pos_embed, positions, axis=0) + cond[:, None]

    def __call__(self, tokens: jax.Array, text: jax.Array, text_mask: jax.Array, bev: jax.Array,
                 drop_text: jax.Array | None = None, drop_bev: jax.Array | None = None,
                 train: bool = False, goal_xz: jax.Array | None = None) -> jax.Array:
        """tokens (B, L) int32, text (B, Lt, Dt), text_mask (B, Lt), bev -> logits (B, L, K+1) float32."""
        if tokens.ndim != 2 or tokens.shape[1] > self.max_len:
            raise ScemosError(f"tokens must be (B, L) with L <= max_len={self.max_len}; got {tuple(tokens.shape)}")
        if self.predict_goal and self.is_initializing():
            self.goal_maps(text, text_mask, bev)  # so that init creates the goal head's parameters
        prefix, valid, cond = self._conditions(text, text_mask, bev, drop_text, drop_bev, goal_xz)
        b, p = valid.shape
        n = tokens.shape[1]
        x = jnp.concatenate([prefix, self._embed(tokens, jnp.arange(n), cond)], axis=1)
        qi = jnp.arange(p + n)[:, None]
        kj = jnp.arange(p + n)[None, :]
        key_ok = jnp.concatenate([valid, jnp.ones((b, n), bool)], axis=1)[:, None, :]
        structure = jnp.where(kj < p, True, (qi >= p) & (kj <= qi))
        mask = (structure[None] & key_ok)[:, None]
        for block in self.blocks:
            x = block(x, mask, train)
        return self.head(self.final_norm(x)[:, p:]).astype(jnp.float32)

    def goal_maps(self, text: jax.Array, text_mask: jax.Array, bev: jax.Array) -> dict:
        """The goal head's maps (models/goal_locator.py) from the true text and BEV (never dropped)."""
        if not self.predict_goal:
            raise ScemosError("this planner has no goal head (model.loss.goal_weight = 0 when it was built)")
        if self.bev_encoder == "cnn":
            view = bev.astype(jnp.float32) / 255.0 - 0.5 if jnp.issubdtype(bev.dtype, jnp.integer) else bev
        else:  # cached patch features on their square grid
            side = int(round(bev.shape[1] ** 0.5))
            view = bev.astype(jnp.float32).reshape(bev.shape[0], side, side, bev.shape[-1])
        return self.goal_head(view, text, text_mask)

    def locate(self, text: jax.Array, text_mask: jax.Array, bev: jax.Array) -> jax.Array:
        """(B, 3) goal estimate (left m, forward m, seconds) in the body frame of the BEV's start."""
        return decode_goal(self.goal_maps(text, text_mask, bev), float(self.bev_extent))

    def init_cache(self, text: jax.Array, text_mask: jax.Array, bev: jax.Array,
                   drop_text: jax.Array | None = None, drop_bev: jax.Array | None = None,
                   goal_xz: jax.Array | None = None) -> None:
        """Run the prefix once and fill the "cache" collection (apply with mutable=["cache"])."""
        prefix, valid, cond = self._conditions(text, text_mask, bev, drop_text, drop_bev, goal_xz)
        b, p = valid.shape
        size = p + self.max_len
        self.cursor(cond, jnp.zeros((), jnp.int32),
                    jnp.concatenate([valid, jnp.zeros((b, self.max_len), bool)], axis=1))
        mask = (valid[:, None, :] & jnp.ones((b, p, 1), bool))[:, None]
        x = prefix
        for block in self.blocks:
            x = block(x, mask, False, cache_mode="prefill", cache_size=size)

    def decode_step(self, token: jax.Array) -> jax.Array:
        """One new input token (B,) int32 -> logits (B, K+1) for the next; updates the cache."""
        cond, pos, key_valid = self.cursor()
        size = key_valid.shape[1]
        p = size - self.max_len
        key_valid = key_valid.at[:, p + pos].set(True)
        x = self._embed(token[:, None], pos[None], cond)
        mask = key_valid[:, None, None, :]
        for block in self.blocks:
            x = block(x, mask, False, cache_mode="step", write_pos=p + pos, cache_size=size)
        self.cursor(index=pos + 1, key_valid=key_valid)
        return self.head(self.final_norm(x[:, 0])).astype(jnp.float32)


def init_cache(model: MotionPlanner, params: Any, text: jax.Array, text_mask: jax.Array, bev: jax.Array,
               drop_text: jax.Array | None = None, drop_bev: jax.Array | None = None,
               goal_xz: jax.Array | None = None) -> Any:
    """The decoding cache (a pytree) after the condition prefix; pass it to `decode_step`."""
    _, state = model.apply({"params": params}, text, text_mask, bev, drop_text, drop_bev, goal_xz,
                           method=MotionPlanner.init_cache, mutable=["cache"])
    return state["cache"]


def decode_step(model: MotionPlanner, params: Any, token: jax.Array, cache: Any) -> tuple[jax.Array, Any]:
    """(logits (B, K+1) for the token after `token` (B,), the updated cache); one step per token."""
    logits, state = model.apply({"params": params, "cache": cache}, token,
                                method=MotionPlanner.decode_step, mutable=["cache"])
    return logits, state["cache"]
