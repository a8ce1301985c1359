"""Hugging Face activation names (`hidden_act`, `dense_act_fn`) -> JAX functions."""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from scemos_jax.errors import DataError

ACTIVATIONS: dict[str, Callable[[jnp.ndarray], jnp.ndarray]] = {
    "relu": jax.nn.relu,
    "gelu": lambda x: jax.nn.gelu(x, approximate=False),  # transformers' "gelu" is the exact erf form
    "gelu_new": lambda x: jax.nn.gelu(x, approximate=True),
    "gelu_pytorch_tanh": lambda x: jax.nn.gelu(x, approximate=True),
    "silu": jax.nn.silu,
    "swish": jax.nn.silu,
}


def activation(name: str, source: str = "config.json") -> Callable[[jnp.ndarray], jnp.ndarray]:
    """The activation called `name`, or a DataError naming the config."""
    if name not in ACTIVATIONS:
        raise DataError(f"{source}: unsupported activation {name!r}; supported: {', '.join(sorted(ACTIVATIONS))}")
    return ACTIVATIONS[name]
