"""`scemos bench pipeline --config CFG --config.data.root=DATA`: batches/s of the task's input
pipeline against its jitted train step at the same batch size (the goal: the pipeline ≥ 3× faster).

The cache must be prepared (`scemos prepare`). One JSON record per measured stream.
"""

from __future__ import annotations

import time

HELP = "input-pipeline batches/s vs the train step's steps/s"


def _rate(fn, count: int, repeats: int) -> float:
    best = float("inf")
    for _ in range(max(1, repeats)):
        start = time.perf_counter()
        for _ in range(count):
            fn()
        best = min(best, time.perf_counter() - start)
    return count / best


def run(args) -> list[dict]:
    import jax

    from scemos_jax import configs
    from scemos_jax.train import input_pipeline
    from scemos_jax.errors import ScemosError

    if not args.config:
        raise ScemosError("bench pipeline needs --config experiments/FILE.py[:variant] and --config.data.root=DATA")
    config = configs.load_config(args.config, getattr(args, "config_overrides", []))
    task_name, batch = str(config.task), int(config.batch_size)
    it = input_pipeline.make_train_iterator(config, task_name, batch, 0, 1)
    sample = next(it)
    for _ in range(2):  # warm the workers, memory maps and samplers
        next(it)
    record = {"bench": "pipeline", "task": task_name, "batch": batch,
              "num_workers": int(config.data.get("num_workers", 0) or 0),
              "pipeline_batches_per_s": _rate(lambda: next(it), 10, int(args.repeats))}
    try:
        from scemos_jax.train.loop import init_state, make_train_step
        from scemos_jax.train.optim import learning_rate_schedule, make_optimizer
        from scemos_jax.train.sharding import make_mesh, shard_batch
        from scemos_jax.train.tasks import get_task

        task = get_task(config)
        mesh = make_mesh(None)
        tx = make_optimizer(config.optimizer, int(config.total_steps))
        step = make_train_step(task, tx, learning_rate_schedule(config.optimizer, int(config.total_steps)), mesh)
        device_batch = shard_batch(sample, mesh)
        holder = {"state": init_state(config, task, tx, mesh, device_batch)}
        rng = jax.random.PRNGKey(0)

        def one():
            holder["state"], metrics = step(holder["state"], device_batch, rng)
            jax.block_until_ready(metrics["loss"])

        one()  # compile
        record["train_steps_per_s"] = _rate(one, 3, int(args.repeats))
        record["pipeline_over_step"] = record["pipeline_batches_per_s"] / record["train_steps_per_s"]
    except ScemosError as exc:
        record["train_step"] = f"not measured: {exc}"
    return [record]
