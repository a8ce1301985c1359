"""Starting a run from trained weights (`config.init_from`); training only part of the model
(`config.train_only`) is the optimiser's (train/optim.py `training_optimizer`).

The use it was built for: the tokenizer's decoder fine-tuned with a new loss while its encoder and
codebook stay fixed, so every motion keeps its tokens and the planner trained on them stays valid.
"""

from __future__ import annotations

import pathlib

import jax.numpy as jnp
from flax import traverse_util

from scemos_jax.errors import DataError
from scemos_jax.train.state import TrainState
from scemos_jax.train.variables_io import decode_variables


def load_initial(state: TrainState, path: str | pathlib.Path) -> TrainState:
    """`state` with its params and other collections replaced by those of the safetensors file
    `path`, which must hold exactly the same variables with the same shapes (DataError naming the
    first that differs). The optimiser state and the step stay those of the fresh state."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise DataError(f"config.init_from: {path}: no such file")
    loaded = decode_variables(path.read_bytes(), path)
    have = traverse_util.flatten_dict(state.variables, sep="/")
    got = traverse_util.flatten_dict(loaded, sep="/")
    for key in sorted(set(have) | set(got)):
        if key not in got:
            raise DataError(f"{path}: has no {key} (the model being trained has it)")
        if key not in have:
            raise DataError(f"{path}: has {key}, which the model being trained does not")
        if tuple(got[key].shape) != tuple(have[key].shape):
            raise DataError(f"{path}: {key} has shape {tuple(got[key].shape)}, the model wants {tuple(have[key].shape)}")
    cast = {k: jnp.asarray(got[k], have[k].dtype) for k in have}
    variables = traverse_util.unflatten_dict(cast, sep="/")
    params = variables.pop("params")
    return state.replace(params=params, extra=variables)
