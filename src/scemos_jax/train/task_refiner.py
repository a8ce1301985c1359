"""Training task of the trajectory refiner: batches {"motion" (B,80,263) (the tokenizer's
reconstructions), "trajectory" (B,80,3) root yaw velocity and body-frame planar velocity}."""

from __future__ import annotations

import numpy as np

from scemos_jax.models.registry import build_loss, build_model
from scemos_jax.train.tasks import Task, init_rngs, loss_block, pipeline_data, pipeline_eval_data


def batch_spec(config) -> dict:
    window = int(config.data.window)
    return {"motion": ((window, 263), np.float32), "trajectory": ((window, 3), np.float32)}


def make_task(config) -> Task:
    model = build_model("refiner", config)
    loss = build_loss("refiner", loss_block(config))

    def init_variables(rng, batch):
        return model.init(init_rngs(rng), batch["motion"])

    def loss_fn(variables, batch, rng):
        value, metrics = loss(model, variables, batch, rng, True)
        return value, (metrics, {})

    def eval_fn(variables, batch, rng):
        value, metrics = loss(model, variables, batch, rng, False)
        return value, metrics

    return Task(name="refiner", init_variables=init_variables, loss_fn=loss_fn,
                make_data=pipeline_data("refiner"), batch_spec=batch_spec(config),
                eval_fn=eval_fn, make_eval_data=pipeline_eval_data("refiner"))
