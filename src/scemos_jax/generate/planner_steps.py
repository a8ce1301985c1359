"""The planner's side of the loop as pure, jit-able functions over a small state pytree.

Two interchangeable implementations of "feed one token, get the logits of the next":
- `cached`: the key/value cache of `MotionPlanner.decode_step` (one new position per call);
- `full`:   no cache; the whole prefix (text, BEV, every motion token so far) is re-run each call,
            on a fixed-length token buffer (the benchmark's `no_cache_token_loop_s`).
With guidance the state holds 2B rows, [conditional; unconditional (both conditions dropped)], and
the returned logits are the guided (B, K+1) ones.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from scemos_jax.generate.sampling import combine_branches
from scemos_jax.models.planner import MotionPlanner


def branch_inputs(text, text_mask, bev, guided: bool):
    """Duplicate the conditions for guidance: -> (text, mask, bev, drop_text, drop_bev), 2B rows if guided."""
    b = text.shape[0]
    if not guided:
        none = jnp.zeros((b,), bool)
        return text, text_mask, bev, none, none
    drop = jnp.concatenate([jnp.zeros((b,), bool), jnp.ones((b,), bool)])
    twice = lambda a: jnp.concatenate([a, a], axis=0)  # noqa: E731
    return twice(text), twice(text_mask), twice(bev), drop, drop


def cached_start(planner: MotionPlanner, params: Any, text, text_mask, bev, guided: bool) -> dict:
    """Run the condition prefix once: state {"cache"}."""
    t, m, v, dt, db = branch_inputs(text, text_mask, bev, guided)
    _, state = planner.apply({"params": params}, t, m, v, dt, db, method=MotionPlanner.init_cache,
                             mutable=["cache"])
    return {"cache": state["cache"]}


def cached_feed(planner: MotionPlanner, params: Any, state: dict, token, scale, guided: bool):
    """Feed token (B,) -> (guided logits (B, K+1), new state)."""
    b = token.shape[0]
    tokens = jnp.concatenate([token, token]) if guided else token
    logits, new = planner.apply({"params": params, "cache": state["cache"]}, tokens,
                                method=MotionPlanner.decode_step, mutable=["cache"])
    return combine_branches(logits, b, scale, guided), {"cache": new["cache"]}


def full_start(planner: MotionPlanner, params: Any, text, text_mask, bev, guided: bool, length: int) -> dict:
    """No-cache state: the conditions and a PAD-filled token buffer (rows, length)."""
    del params
    t, m, v, dt, db = branch_inputs(text, text_mask, bev, guided)
    pad = planner.codebook_size + 1
    return {"text": t, "mask": m, "bev": v, "drop_text": dt, "drop_bev": db,
            "tokens": jnp.full((t.shape[0], length), pad, jnp.int32), "n": jnp.zeros((), jnp.int32)}


def full_feed(planner: MotionPlanner, params: Any, state: dict, token, scale, guided: bool):
    """Append token (B,) and re-run the whole sequence -> (guided logits (B, K+1), new state)."""
    b = token.shape[0]
    tokens = jnp.concatenate([token, token]) if guided else token
    buf = jax.lax.dynamic_update_slice_in_dim(state["tokens"], tokens[:, None], state["n"], axis=1)
    logits = planner.apply({"params": params}, buf, state["text"], state["mask"], state["bev"],
                           state["drop_text"], state["drop_bev"])
    last = jax.lax.dynamic_index_in_dim(logits, state["n"], axis=1, keepdims=False)
    return combine_branches(last, b, scale, guided), {**state, "tokens": buf, "n": state["n"] + 1}
