"""Training task of the planner: batches {"tokens", "targets", "loss_mask" (B,L), "text" (B,Lt,Dt),
"text_mask" (B,Lt), and "bev_image" (B,S,S,3) with the BEV CNN or "bev" (B,49,Db) with cached features}."""

from __future__ import annotations

import numpy as np

from scemos_jax.models.registry import build_loss, build_planner
from scemos_jax.train.tasks import Task, init_rngs, loss_block, model_block, pipeline_data


def build_model(config):
    block = model_block(config)
    block["bev_encoder"] = "cnn" if config.encoders.bev == "cnn" else "features"
    return build_planner(block)


def batch_spec(config) -> dict:
    n, lt, k = int(config.data.sequence_tokens), int(config.data.text_len), int(config.model.codebook_size)
    spec = {"tokens": ((n,), np.int32, k), "targets": ((n,), np.int32, k + 1),
            "loss_mask": ((n,), np.float32), "text": ((lt, int(config.encoders.text_dim)), np.float32),
            "text_mask": ((lt,), np.bool_)}
    if config.encoders.bev == "cnn":
        spec["bev_image"] = ((int(config.data.bev_size),) * 2 + (3,), np.uint8, 256)
    else:
        spec["bev"] = ((int(config.model.num_bev_tokens), int(config.encoders.bev_dim)), np.float32)
    return spec


def make_task(config) -> Task:
    model = build_model(config)
    loss = build_loss("planner", loss_block(config))

    def init_variables(rng, batch):
        bev = batch["bev_image"] if model.bev_encoder == "cnn" else batch["bev"]
        return model.init(init_rngs(rng), batch["tokens"], batch["text"], batch["text_mask"], bev, train=False)

    def loss_fn(variables, batch, rng):
        value, metrics = loss(model, variables, batch, rng, True)
        return value, (metrics, {})

    return Task(name="planner", init_variables=init_variables, loss_fn=loss_fn,
                make_data=pipeline_data("planner"), batch_spec=batch_spec(config))
