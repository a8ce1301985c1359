"""The train state: everything a run needs to continue exactly, as one pytree."""

from __future__ import annotations

from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np


@flax.struct.dataclass
class TrainState:
    """step: int32 scalar, updates done so far (the first update makes it 1).
    params: the trainable parameters. opt_state: the optax state.
    extra: the model's other variable collections (e.g. the codebook's EMA statistics), updated by the loss.
    rng: the run's base PRNG key data (uint32 (2,)); step s uses fold_in(rng, s).
    """

    step: jax.Array
    params: Any
    opt_state: Any
    extra: Any
    rng: jax.Array

    @property
    def variables(self) -> dict:
        return {"params": self.params, **self.extra}


def create_state(variables: dict, tx, seed: int) -> TrainState:
    """A fresh state from model variables ({"params": ..., other collections ...})."""
    variables = dict(variables)
    params = variables.pop("params")
    return TrainState(
        step=jnp.zeros((), jnp.int32),
        params=params,
        opt_state=tx.init(params),
        extra=variables,
        rng=jax.random.key_data(jax.random.PRNGKey(seed)),
    )


def all_finite(tree) -> jax.Array:
    """True when every floating-point leaf of `tree` is finite (a scalar bool array)."""
    leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)
              if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating)]
    return jnp.all(jnp.stack(leaves)) if leaves else jnp.asarray(True)


def host_copy(tree) -> Any:
    """A numpy copy of a (replicated) pytree, readable on every process."""
    def one(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            return np.asarray(x.addressable_data(0))
        return np.asarray(x)
    return jax.tree.map(one, tree)
