"""Training task of the motion tokenizer (VQ-VAE): batches {"motion" (B,80,263), "norm_mean",
"norm_std" (B,263) (the normalisation stats, for the root trajectory loss), "heightmap" (B,20,g,g)
or "voxels" (B,20,g,g,g) per config.scene.repr}; the codebook's EMA state is the mutable collection."""

from __future__ import annotations

import functools

import numpy as np

from scemos_jax.models import losses
from scemos_jax.models.registry import build_loss, build_model
from scemos_jax.train.tasks import Task, init_rngs, loss_block, pipeline_data, pipeline_eval_data


def batch_spec(config) -> dict:
    window, n_tok, g = int(config.data.window), int(config.data.tokens_per_window), int(config.scene.grid)
    dim = int(config.model.input_dim)
    spec = {"motion": ((window, dim), np.float32), "norm_mean": ((dim,), np.float32),
            "norm_std": ((dim,), np.float32)}
    if config.scene.repr == "heightmap":
        spec["heightmap"] = ((n_tok, g, g), np.float32)
    elif config.scene.repr == "voxel":
        spec["voxels"] = ((n_tok, g, g, g), np.float32)
    return spec


def make_task(config) -> Task:
    model = build_model("tokenizer", config)
    loss = functools.partial(build_loss("tokenizer", loss_block(config)), fps=float(config.data.fps))

    def init_variables(rng, batch):
        return model.init(init_rngs(rng), batch["motion"], losses.scene_input(model, batch), train=False)

    def loss_fn(variables, batch, rng):
        value, (metrics, codebook) = loss(model, variables, batch, rng, True)
        return value, (metrics, {"codebook": codebook})

    def eval_fn(variables, batch, rng):
        value, (metrics, _) = loss(model, variables, batch, rng, False)
        return value, metrics

    return Task(name="tokenizer", init_variables=init_variables, loss_fn=loss_fn,
                make_data=pipeline_data("tokenizer"), batch_spec=batch_spec(config),
                eval_fn=eval_fn, make_eval_data=pipeline_eval_data("tokenizer"))
