"""The per-model adapter between a model and the shared loop.

A task says how to initialise the model's variables from a sample batch, what the loss is, and
where the training batches come from. Each model has one `task_<name>.py` defining
`make_task(config) -> Task`; `get_task(config)` picks it by `config.task`.
"""

from __future__ import annotations

import dataclasses
import importlib
from typing import Any, Callable, Mapping

import jax
import ml_collections

from scemos_jax.errors import ScemosError

# (variables, batch, rng) -> (loss, (metrics, updated non-param collections))
LossFn = Callable[[dict, Mapping[str, jax.Array], jax.Array], tuple[jax.Array, tuple[dict, dict]]]
# (rng, batch) -> variables {"params": ..., other collections ...}
InitFn = Callable[[jax.Array, Mapping[str, jax.Array]], dict]
# (config, local_batch_size, process_index, process_count) -> grain DatasetIterator of numpy batches
DataFn = Callable[[ml_collections.ConfigDict, int, int, int], Any]
# (variables, batch, rng) -> (loss, metrics): the loss with the model in evaluation mode
EvalFn = Callable[[dict, Mapping[str, jax.Array], jax.Array], tuple[jax.Array, dict]]

TASK_MODULES = {
    "tokenizer": "scemos_jax.train.task_tokenizer",
    "planner": "scemos_jax.train.task_planner",
    "refiner": "scemos_jax.train.task_refiner",
    "evaluator": "scemos_jax.train.task_evaluator",
}


@dataclasses.dataclass(frozen=True)
class Task:
    """name: for logs. init_variables, loss_fn: pure, traced under jit.
    make_data: the training stream; its iterator must have get_state/set_state (grain), which the
    checkpoint stores so a resumed run sees exactly the batches an uninterrupted one would.
    batch_spec: {key: (per-example shape, dtype)} of one batch row, for benchmarks and synthetic batches.
    eval_fn, make_eval_data: the loss in evaluation mode (no dropout, no codebook update) and one
    ordered pass over the val split (the last batch padded, rows of weight 0), for validation while
    training (`eval_every`); None where a task has none.
    """

    name: str
    init_variables: InitFn
    loss_fn: LossFn
    make_data: DataFn
    batch_spec: Mapping[str, tuple[tuple[int, ...], Any]]
    eval_fn: EvalFn | None = None
    make_eval_data: DataFn | None = None


def get_task(config: ml_collections.ConfigDict, data: DataFn | None = None) -> Task:
    """The task named by `config.task`; `data` replaces its data source (tests and benchmarks)."""
    name = config.get("task")
    if name not in TASK_MODULES:
        raise ScemosError(f"config.task must be one of {', '.join(TASK_MODULES)}, got {name!r}")
    task = importlib.import_module(TASK_MODULES[name]).make_task(config)
    return dataclasses.replace(task, make_data=data) if data is not None else task


def pipeline_data(task_name: str) -> DataFn:
    """The real training stream, from `scemos_jax.train.input_pipeline.make_train_iterator`."""

    def make(config, local_batch: int, process_index: int, process_count: int):
        from scemos_jax.train import input_pipeline

        if not str(config.data.get("root", "")):
            raise ScemosError("config.data.root is not set; pass --config.data.root=DATA")
        return input_pipeline.make_train_iterator(config, task_name, local_batch, process_index, process_count)

    return make


def pipeline_eval_data(task_name: str) -> DataFn:
    """One ordered pass over the val split, from `scemos_jax.train.input_pipeline.make_eval_iterator`."""

    def make(config, local_batch: int, process_index: int, process_count: int):
        from scemos_jax.train import input_pipeline

        return input_pipeline.make_eval_iterator(config, task_name, local_batch, process_index, process_count, split="val")

    return make


def init_rngs(rng: jax.Array) -> dict[str, jax.Array]:
    """Every RNG stream a model may ask for at init."""
    k_params, k_dropout, k_reset = jax.random.split(rng, 3)
    return {"params": k_params, "dropout": k_dropout, "reset": k_reset}


def loss_block(config: ml_collections.ConfigDict) -> dict:
    return dict(config.model.get("loss", ml_collections.ConfigDict()).to_dict())
