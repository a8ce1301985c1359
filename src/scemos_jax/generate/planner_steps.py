"""The planner's side of the loop as pure, jit-able functions over a small state pytree.

Two interchangeable implementations of "feed one token, get the logits of the next":
- `cached`: the key/value cache of `MotionPlanner.decode_step` (one new position per call);
- `full`:   no cache; the whole prefix (text, BEV, every motion token so far) is re-run each call,
            on a fixed-length token buffer (the benchmark's `no_cache_token_loop_s`).
With guidance the state holds 2B rows, [conditional; unconditional (both conditions dropped)], and
the returned logits are the guided (B, K+1) ones.

Exact savings, none of which changes what the planner computes:
- `generation_planner`: the planner read as a features planner (its BEV CNN runs once per chunk on
  the B images in `bev_features`, not on 2B rows) with only the `length` motion positions a chunk
  uses (`pos_embed[:length]`), so the cache and every step's attention are that much shorter;
- `trim_text`: text positions after the batch's last valid one are dropped (they are masked keys,
  whose softmax weight is exactly 0), to a power-of-two length so compiled shapes stay few;
- the unconditional prefix drops text and BEV (and the goal with it), so it is the same for every
  chunk: `null_cache` computes it once per shape and `join_branches` stacks it under each chunk's
  conditional rows.
The prefix and each step are the planner's own `init_cache` / `decode_step` (models/planner.py).
`goal_xz` (B, 2) body-frame metres is the goal of a goal-input planner (generate/goals.py), else None.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from scemos_jax.encoders.text import pad_bucket
from scemos_jax.generate.sampling import combine_branches
from scemos_jax.models.planner import MotionPlanner, decode_step, init_cache


def generation_planner(planner: MotionPlanner, params: Any, length: int) -> tuple[MotionPlanner, Any]:
    """(features planner with max_len = length, its params: no CNN, the first `length` positions)."""
    rest = {k: v for k, v in params.items() if k != "bev_cnn"}
    rest["pos_embed"] = params["pos_embed"][:length]
    return planner.clone(bev_encoder="features", max_len=int(length)), rest


def bev_features(planner: MotionPlanner, params: Any, bev) -> jax.Array:
    """BEV input of the original planner (images for its CNN, or features) -> features (B, 49, D)."""
    if planner.bev_encoder == "cnn":
        return planner.apply({"params": params}, bev, method=lambda mdl, x: mdl.bev_cnn(x))
    return jnp.asarray(bev, jnp.float32)


def trim_text(text: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop text positions after the last valid one of the batch (kept: a power of two, >= 1)."""
    valid = np.flatnonzero(np.asarray(mask, bool).any(axis=0))
    keep = pad_bucket(int(valid[-1]) + 1 if len(valid) else 1, text.shape[1])
    return text[:, :keep], mask[:, :keep]


def prefix_cache(planner: MotionPlanner, params: Any, text, text_mask, feats, drop: bool, goal_xz=None) -> Any:
    """The cache after the condition prefix of B rows, all conditional (drop False) or all dropped."""
    flags = jnp.full((text.shape[0],), drop)
    return init_cache(planner, params, text, text_mask, feats, flags, flags, goal_xz)


def null_cache(planner: MotionPlanner, params: Any, text, text_mask, feats) -> Any:
    """The unconditional prefix (inputs only give the shapes: both conditions, and the goal, are dropped)."""
    goal = jnp.zeros((text.shape[0], 2), jnp.float32) if planner.goal_input else None
    return prefix_cache(planner, params, jnp.zeros_like(text), jnp.zeros_like(text_mask), jnp.zeros_like(feats),
                        True, goal)


def join_branches(cond: Any, uncond: Any) -> dict:
    """State {"cache"} of 2B rows [cond; uncond]; the scalar step index is shared."""
    return {"cache": jax.tree_util.tree_map(lambda c, u: c if c.ndim == 0 else jnp.concatenate([c, u]),
                                            cond, uncond)}


def cached_feed(planner: MotionPlanner, params: Any, state: dict, token, scale, guided: bool):
    """Feed token (B,) -> (guided logits (B, K+1), new state)."""
    b = token.shape[0]
    tokens = jnp.concatenate([token, token]) if guided else token
    logits, cache = decode_step(planner, params, tokens, state["cache"])
    return combine_branches(logits, b, scale, guided), {"cache": cache}


def branch_inputs(text, text_mask, feats, guided: bool, goal_xz=None):
    """Duplicate the conditions for guidance: -> (text, mask, feats, drop_text, drop_bev, goal_xz), 2B
    rows if guided (the unconditional rows' goal is dropped with their BEV)."""
    b = text.shape[0]
    if not guided:
        none = jnp.zeros((b,), bool)
        return text, text_mask, feats, none, none, goal_xz
    drop = jnp.concatenate([jnp.zeros((b,), bool), jnp.ones((b,), bool)])
    twice = lambda a: None if a is None else jnp.concatenate([a, a], axis=0)  # noqa: E731
    return twice(text), twice(text_mask), twice(feats), drop, drop, twice(goal_xz)


def full_start(planner: MotionPlanner, text, text_mask, feats, guided: bool, length: int, goal_xz=None) -> dict:
    """No-cache state: the conditions and a PAD-filled token buffer (rows, length)."""
    t, m, v, dt, db, g = branch_inputs(text, text_mask, feats, guided, goal_xz)
    pad = planner.codebook_size + 1
    return {"text": t, "mask": m, "bev": v, "drop_text": dt, "drop_bev": db, "goal": g,
            "tokens": jnp.full((t.shape[0], length), pad, jnp.int32), "n": jnp.zeros((), jnp.int32)}


def full_feed(planner: MotionPlanner, params: Any, state: dict, token, scale, guided: bool):
    """Append token (B,) and re-run the whole sequence -> (guided logits (B, K+1), new state)."""
    b = token.shape[0]
    tokens = jnp.concatenate([token, token]) if guided else token
    buf = jax.lax.dynamic_update_slice_in_dim(state["tokens"], tokens[:, None], state["n"], axis=1)
    logits = planner.apply({"params": params}, buf, state["text"], state["mask"], state["bev"],
                           state["drop_text"], state["drop_bev"], goal_xz=state["goal"])
    last = jax.lax.dynamic_index_in_dim(logits, state["n"], axis=1, keepdims=False)
    return combine_branches(last, b, scale, guided), {**state, "tokens": buf, "n": state["n"] + 1}
