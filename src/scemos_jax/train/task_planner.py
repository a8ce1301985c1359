"""Training task of the planner: batches {"tokens", "targets", "loss_mask" (B,L), "text" (B,Lt,Dt),
"text_mask" (B,Lt), "goal" (B,3), and "bev_image" (B,S,S,3) with the BEV CNN or "bev" (B,49,Db) with
cached features}. `goal_validation` scores the goal head on the val split against chance."""

from __future__ import annotations

import numpy as np

from scemos_jax.models.registry import build_loss, build_model
from scemos_jax.train.tasks import Task, init_rngs, loss_block, pipeline_data, pipeline_eval_data


def batch_spec(config) -> dict:
    n, lt, k = int(config.data.sequence_tokens), int(config.data.text_len), int(config.model.codebook_size)
    spec = {"tokens": ((n,), np.int32, k), "targets": ((n,), np.int32, k + 1),
            "loss_mask": ((n,), np.float32), "text": ((lt, int(config.encoders.text_dim)), np.float32),
            "text_mask": ((lt,), np.bool_), "goal": ((3,), np.float32)}
    if config.encoders.bev == "cnn":
        spec["bev_image"] = ((int(config.data.bev_size),) * 2 + (3,), np.uint8, 256)
    else:
        spec["bev"] = ((int(config.model.num_bev_tokens), int(config.encoders.bev_dim)), np.float32)
    return spec


def make_task(config) -> Task:
    model = build_model("planner", config)
    loss = build_loss("planner", loss_block(config))

    def init_variables(rng, batch):
        bev = batch["bev_image"] if model.bev_encoder == "cnn" else batch["bev"]
        goal_xz = batch["goal"][:, :2] if model.goal_input else None  # the goal token's parameters
        return model.init(init_rngs(rng), batch["tokens"], batch["text"], batch["text_mask"], bev, train=False,
                          goal_xz=goal_xz)

    def loss_fn(variables, batch, rng):
        value, metrics = loss(model, variables, batch, rng, True)
        return value, (metrics, {})

    def eval_fn(variables, batch, rng):
        value, metrics = loss(model, variables, batch, rng, False)
        return value, metrics

    return Task(name="planner", init_variables=init_variables, loss_fn=loss_fn,
                make_data=pipeline_data("planner"), batch_spec=batch_spec(config),
                eval_fn=eval_fn, make_eval_data=pipeline_eval_data("planner"))


def goal_validation(config, variables, batch_size: int = 32, split: str = "val") -> dict:
    """The goal head on every chunk of `split` (recorded starts, context kept, no condition dropped):
    {"goal_err_m", "goal_err_s"} and the chance level {"goal_chance_m", "goal_chance_s"} of always
    predicting the mean goal of the train split's chunks, with "chunks" (how many were scored)."""
    import jax
    import jax.numpy as jnp

    from scemos_jax.train import input_pipeline
    from scemos_jax.models.losses import goal_errors

    model = build_model("planner", config)
    reference = jnp.asarray(train_goal_mean(config))

    @jax.jit
    def predict(batch):
        bev = batch["bev_image"] if model.bev_encoder == "cnn" else batch["bev"]
        return model.apply(variables, batch["text"], batch["text_mask"], bev, method="locate")

    sums, total = {}, 0.0
    for batch in input_pipeline.make_eval_iterator(config, "planner", batch_size, split=split):
        batch = {k: jnp.asarray(v) for k, v in batch.items()}
        n = float(batch["weight"].sum())
        errs = goal_errors(predict(batch), batch["goal"], batch["weight"], reference)
        for k, v in errs.items():
            sums[k] = sums.get(k, 0.0) + float(v) * n
        total += n
    return {**{k: v / max(total, 1.0) for k, v in sums.items()}, "chunks": int(total)}


def train_goal_mean(config) -> np.ndarray:
    """(3,) mean goal (left m, forward m, seconds) of the recorded chunks of the train split."""
    from scemos_jax.train import input_pipeline

    records, loader = input_pipeline.make_source(config, "planner", "train")
    goals = [loader.goal(i) for i in range(len(records))]
    return np.mean(goals, axis=0).astype(np.float32) if goals else np.zeros(3, np.float32)
