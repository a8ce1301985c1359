"""Cheap variables for model tests: shapes from `jax.eval_shape(model.init)`, values from numpy.

Random initialisers cost seconds of XLA compile per parameter tensor on a CPU; tests that only need
*some* well-scaled parameters fill the shapes with a seeded numpy draw instead (kernels
N(0, 1/fan_in), biases 0, norm scales 1, codebook EMA statistics consistent with the codebook).
One test per model still runs the model's own `init`.
"""

from __future__ import annotations

import jax
import numpy as np


def numpy_variables(model, *args, seed: int = 0, **kwargs):
    """Variables with the structure of model.init(key, *args, **kwargs), drawn with numpy."""
    shapes = jax.eval_shape(lambda: model.init(jax.random.key(0), *args, **kwargs))
    rng = np.random.default_rng(seed)

    def fill(path, leaf):
        name = str(getattr(path[-1], "key", path[-1]))
        if name in ("bias", "cluster_size") or leaf.ndim == 0:
            value = np.ones(leaf.shape) if name in ("cluster_size", "scale") else np.zeros(leaf.shape)
        elif name == "scale":
            value = np.ones(leaf.shape)
        elif np.issubdtype(leaf.dtype, np.integer) or leaf.dtype == bool:
            value = np.zeros(leaf.shape)
        else:
            fan_in = int(np.prod(leaf.shape[:-1])) if leaf.ndim > 1 else leaf.shape[0]
            value = rng.normal(size=leaf.shape) / np.sqrt(max(fan_in, 1))
        return np.asarray(value, dtype=leaf.dtype)

    variables = jax.tree_util.tree_map_with_path(fill, shapes)
    for holder in _codebook_holders(variables.get("codebook", {})):
        holder["codebook"] = rng.normal(size=holder["codebook"].shape).astype(np.float32)
        holder["embed_sum"] = holder["codebook"].copy()
    return jax.tree.map(jax.numpy.asarray, variables)


def _codebook_holders(tree):
    if isinstance(tree, dict):
        if "codebook" in tree and "embed_sum" in tree:
            yield tree
        else:
            for v in tree.values():
                yield from _codebook_holders(v)
