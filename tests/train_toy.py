"""A small stand-in task for the training-loop tests: an MLP with dropout and a mutable "stats"
collection (an EMA of the inputs, updated by the loss like the VQ codebook state), fed by a grain
pipeline (shuffle, map, batch, per-process slice). Runnable as a script for the subprocess tests:

    python tests/train_toy.py WORKDIR [--devices N] [--gate FILE --gate-step S] [--nan-step S] [--steps T]
        [--coordinator HOST:PORT --num-processes N --process-id I]  (joined as `scemos train` joins)

`subprocess_env(cache_dir)` is the environment the subprocess tests run it in (see there).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

if __name__ == "__main__":
    # tensorboardX imports torch (seconds of CPU per process) only to recognise torch tensors;
    # with torch marked absent it falls back to numpy, which is all the toy run logs.
    sys.modules.setdefault("torch", None)

import flax.linen as nn
import grain
import jax
import jax.numpy as jnp
import ml_collections
import numpy as np

IN_DIM, OUT_DIM, N_EXAMPLES = 6, 3, 200

# Subprocess tests compare runs of one program with each other (killed vs uninterrupted, two
# processes vs one, 8 devices vs 1), so XLA's slow backend optimisations buy nothing there: both
# sides of every comparison are compiled with the same flags.
FAST_XLA_FLAGS = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"


def subprocess_env(cache_dir=None, xla_flags: str = "") -> dict:
    """Environment for a toy-training subprocess: CPU only, fast XLA flags (plus `xla_flags`), and,
    with `cache_dir`, JAX's persistent compilation cache there, so that a later process of the same
    test (the rerun after a SIGKILL) loads the executables the earlier ones compiled."""
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "XLA_FLAGS": f"{FAST_XLA_FLAGS} {xla_flags}".strip()}
    if cache_dir is not None:
        env.update(JAX_COMPILATION_CACHE_DIR=str(cache_dir), JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
                   JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0")
    return env


def skip_plots(monkeypatch=None) -> None:
    """The loss plot (matplotlib import and rendering, ~1.5 s of CPU) is not part of what the
    subprocess tests compare; test_train_logs.py checks the plots of an in-process run. In a test's
    own process pass its `monkeypatch`, so the plots come back for the tests after it."""
    from scemos_jax.train import logging as run_logging
    if monkeypatch is None:  # a subprocess of its own
        run_logging.plot_metrics = lambda workdir: []
    else:
        monkeypatch.setattr(run_logging, "plot_metrics", lambda workdir: [])


class ToyModel(nn.Module):
    hidden: int = 32

    @nn.compact
    def __call__(self, x, train: bool):
        mean = self.variable("stats", "mean", jnp.zeros, (x.shape[-1],), jnp.float32)
        if train and not self.is_initializing():
            mean.value = 0.9 * mean.value + 0.1 * jnp.mean(x, axis=0)
        h = nn.gelu(nn.Dense(self.hidden)(x - mean.value))
        h = nn.Dropout(0.1, deterministic=not train)(h)
        return nn.Dense(OUT_DIM)(h)


def toy_config(**overrides) -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.task = "toy"
    c.seed = 0
    c.total_steps = 20
    c.batch_size = 8
    c.log_every = 1
    c.checkpoint_every = 5
    c.keep_checkpoints = 3
    c.checkpoint_async = False
    c.plot_every_checkpoint = False
    c.optimizer = ml_collections.ConfigDict(dict(
        name="adamw", lr=3e-3, weight_decay=1e-4, warmup_steps=3, decay="cosine",
        final_lr_fraction=0.0, clip_norm=1.0, b1=0.9, b2=0.999))
    c.data = ml_collections.ConfigDict(dict(shuffle_seed=3, nan_step=-1, gate="", gate_step=-1))
    for k, v in overrides.items():
        node = c
        *head, leaf = k.split(".")
        for h in head:
            node = node[h]
        node[leaf] = v
    return c


def _examples() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    x = rng.standard_normal((N_EXAMPLES, IN_DIM)).astype(np.float32)
    w = rng.standard_normal((IN_DIM, OUT_DIM)).astype(np.float32)
    return x, (np.tanh(x @ w) + 0.05 * rng.standard_normal((N_EXAMPLES, OUT_DIM))).astype(np.float32)


def make_data(config, local_batch, process_index, process_count):
    x, y = _examples()
    global_batch = local_batch * process_count
    nan_step, gate, gate_step = int(config.data.nan_step), str(config.data.gate), int(config.data.gate_step)

    def finish(index, batch):
        step = index + 1  # batch `index` feeds update `index + 1`
        if gate and step >= gate_step:
            while not os.path.exists(gate):  # hold the run here until the test has killed it
                time.sleep(0.05)
        if step == nan_step:
            batch = {**batch, "x": np.full_like(batch["x"], np.nan)}
        lo = process_index * local_batch
        return {k: v[lo:lo + local_batch] for k, v in batch.items()}

    ds = (grain.MapDataset.range(N_EXAMPLES).shuffle(seed=int(config.data.shuffle_seed)).repeat()
          .map(lambda i: {"x": x[i], "y": y[i]}).batch(global_batch, drop_remainder=True)
          .map_with_index(finish))
    return iter(ds.to_iter_dataset(grain.ReadOptions(num_threads=1, prefetch_buffer_size=2)))


def make_eval_data(config, local_batch, process_index, process_count):
    """A held-out set of 20 examples in order, the last batch padded with rows of weight 0."""
    rng = np.random.default_rng(1)
    x = rng.standard_normal((20, IN_DIM)).astype(np.float32)
    y = np.tanh(x @ np.random.default_rng(0).standard_normal((IN_DIM, OUT_DIM)).astype(np.float32))
    for lo in range(0, len(x), local_batch):
        n = min(local_batch, len(x) - lo)
        pad = local_batch - n
        yield {"x": np.concatenate([x[lo:lo + n], np.zeros((pad, IN_DIM), np.float32)]),
               "y": np.concatenate([y[lo:lo + n], np.zeros((pad, OUT_DIM), np.float32)]),
               "weight": np.array([1.0] * n + [0.0] * pad, np.float32)}


def make_task(config=None, data=None):
    from scemos_jax.train.tasks import Task

    model = ToyModel()

    def init_variables(rng, batch):
        return model.init({"params": rng}, batch["x"], train=False)

    def loss_fn(variables, batch, rng):
        pred, updates = model.apply(variables, batch["x"], train=True, rngs={"dropout": rng}, mutable=["stats"])
        loss = jnp.mean((pred - batch["y"]) ** 2)
        return loss, ({"mae": jnp.mean(jnp.abs(pred - batch["y"]))}, updates)

    def eval_fn(variables, batch, rng):
        pred = model.apply(variables, batch["x"], train=False)
        return jnp.mean((pred - batch["y"]) ** 2), {"mae": jnp.mean(jnp.abs(pred - batch["y"]))}

    return Task(name="toy", init_variables=init_variables, loss_fn=loss_fn, make_data=data or make_data,
                batch_spec={"x": ((IN_DIM,), np.float32), "y": ((OUT_DIM,), np.float32)},
                eval_fn=eval_fn, make_eval_data=make_eval_data)


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("workdir")
    p.add_argument("--devices", type=int, default=0)
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--gate", default="")
    p.add_argument("--gate-step", type=int, default=-1)
    p.add_argument("--nan-step", type=int, default=-1)
    p.add_argument("--async-checkpoints", action="store_true")
    from scemos_jax.train import distributed

    distributed.add_arguments(p)  # --coordinator, --num-processes, --process-id, as `scemos train` has them
    args = p.parse_args(argv)
    distributed.initialize(args)
    from scemos_jax.errors import ScemosError
    from scemos_jax.train.loop import train

    skip_plots()

    config = toy_config(total_steps=args.steps, **{"data.gate": args.gate, "data.gate_step": args.gate_step,
                                                   "data.nan_step": args.nan_step,
                                                   "checkpoint_async": bool(args.async_checkpoints)})
    devices = jax.devices()[: args.devices] if args.devices else None
    try:
        train(config, args.workdir, make_task(config), devices=devices, progress=False)
    except ScemosError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
