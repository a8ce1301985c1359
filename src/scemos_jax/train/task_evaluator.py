"""Training task of the motion evaluator (FID features): batches {"motion" (B,80,263),
"text" (B,Lt,Dt), "text_mask" (B,Lt)}, contrastive motion-text loss."""

from __future__ import annotations

import numpy as np

from scemos_jax.models.registry import build_loss, build_model
from scemos_jax.train.tasks import Task, init_rngs, loss_block, pipeline_data, pipeline_eval_data


def batch_spec(config) -> dict:
    window, lt = int(config.data.window), int(config.data.text_len)
    return {"motion": ((window, int(config.model.input_dim)), np.float32),
            "text": ((lt, int(config.encoders.text_dim)), np.float32), "text_mask": ((lt,), np.bool_)}


def make_task(config) -> Task:
    model = build_model("evaluator", config)
    loss = build_loss("evaluator", loss_block(config))

    def init_variables(rng, batch):
        return model.init(init_rngs(rng), batch["motion"], None, batch["text"], batch["text_mask"], train=False)

    def loss_fn(variables, batch, rng):
        value, metrics = loss(model, variables, batch, rng, True)
        return value, (metrics, {})

    def eval_fn(variables, batch, rng):
        value, metrics = loss(model, variables, batch, rng, False)
        return value, metrics

    return Task(name="evaluator", init_variables=init_variables, loss_fn=loss_fn,
                make_data=pipeline_data("evaluator"), batch_spec=batch_spec(config),
                eval_fn=eval_fn, make_eval_data=pipeline_eval_data("evaluator"))
