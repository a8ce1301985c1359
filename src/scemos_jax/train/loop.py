"""The shared training loop: one jitted step per update, logs, checkpoints, resume, NaN guard.

`train(config, workdir, task)` runs `config.total_steps` updates (steps count from 1). Metrics are
logged as their mean over the steps since the previous log (every `log_every` steps and at every
checkpoint), read back from the device only then. Rerunning
it on the same workdir resumes from the newest intact checkpoint and ends with exactly the
parameters and logged losses of an uninterrupted run.
"""

from __future__ import annotations

import contextlib
import math
import pathlib
import sys
from typing import Sequence

import jax
import jax.numpy as jnp
import ml_collections
import optax
from tqdm import tqdm

from scemos_jax import configs, folder_safety
from scemos_jax.errors import ScemosError
from scemos_jax.train import distributed, finetune, logging as run_logging
from scemos_jax.train.checkpoint import BEST_FOLDER, Checkpointer, abstract_like, saved_steps
from scemos_jax.train.optim import learning_rate_schedule, trained_modules, training_optimizer
from scemos_jax.train.sharding import local_batch_size, make_mesh, replicate, replicated, shard_batch
from scemos_jax.train.state import TrainState, all_finite, create_state, host_copy
from scemos_jax.train.tasks import Task


class TrainingDiverged(ScemosError):
    """The loss became NaN or infinite; the run stopped without writing a checkpoint."""


def make_train_step(task: Task, tx: optax.GradientTransformation, schedule, mesh, train_extra: bool = True):
    """`train_step(state, batch, rng) -> (state, metrics)`, jitted with the state donated.

    rng is the run's base key; the step's randomness is fold_in(rng, step) with step = state.step + 1.
    train_extra False: the collections other than params (the codebook) keep their values.
    """

    def train_step(state: TrainState, batch, rng):
        step = state.step + 1
        key = jax.random.fold_in(rng, step)

        def loss_of(params):
            return task.loss_fn({"params": params, **state.extra}, batch, key)

        (loss, (metrics, new_extra)), grads = jax.value_and_grad(loss_of, has_aux=True)(state.params)
        updates, opt_state = tx.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        out = {"loss": loss, **metrics, "grad_norm": optax.global_norm(grads), "lr": schedule(state.step)}
        extra = {**state.extra, **dict(new_extra)} if train_extra else state.extra
        new_state = state.replace(step=step, params=params, opt_state=opt_state, extra=extra)
        return new_state, out

    rep = replicated(mesh)
    return jax.jit(train_step, donate_argnums=(0,), out_shardings=(rep, rep))


_add_metrics = jax.jit(lambda total, metrics: jax.tree.map(jnp.add, total, metrics))


class MetricsInterval:
    """Step metrics summed on the device and read back once per interval, as their mean.

    Reading a value back every step would stall an accelerator between steps (the host waits for
    the step to finish before it can dispatch the next one); adding on the device does not.
    """

    def __init__(self, last_step: int):
        self.last_step, self.total, self.count = int(last_step), None, 0

    def add(self, metrics) -> None:
        self.total = metrics if self.total is None else _add_metrics(self.total, metrics)
        self.count += 1

    def fetch(self, step: int) -> tuple[dict, int]:
        """(host means over the steps since the last fetch, the first of those steps); starts anew."""
        mean = {k: float(v) / self.count for k, v in host_copy(self.total).items()}
        first = self.last_step + 1
        self.last_step, self.total, self.count = int(step), None, 0
        return mean, first


class Validation:
    """A fixed set of validation batches, the same at every evaluation: the first `eval_batches`
    full batches of the task's ordered pass over the val split (a padded tail batch is left out),
    and the jitted evaluation-mode loss. `run` -> {"val_loss", "val_<metric>": mean over them}."""

    def __init__(self, task: Task, config, mesh):
        wanted = int(config.get("eval_batches", 8))
        local = local_batch_size(int(config.batch_size), mesh)
        host = []
        for batch in task.make_eval_data(config, local, jax.process_index(), jax.process_count()):
            if "weight" in batch and not (batch["weight"] > 0).all():
                continue
            host.append({k: v for k, v in batch.items() if k != "weight"})
            if len(host) == wanted:
                break
        # Host shards may differ by a record, so by a full batch: every process evaluates as many.
        self.batches = [shard_batch(b, mesh) for b in host[:distributed.fewest(len(host))]]
        if not self.batches:
            raise ScemosError(f"eval_every: the val split gives no full batch of {config.batch_size} "
                              f"{task.name} examples; lower batch_size or set eval_every=0")

        def evaluate(params, extra, batch, rng):
            loss, metrics = task.eval_fn({"params": params, **extra}, batch, rng)
            return {"loss": loss, **metrics}

        self._evaluate = jax.jit(evaluate, out_shardings=replicated(mesh))

    def run(self, state: TrainState, rng) -> dict:
        total = None
        for batch in self.batches:
            metrics = self._evaluate(state.params, state.extra, batch, rng)
            total = metrics if total is None else _add_metrics(total, metrics)
        return {f"val_{k}": float(v) / len(self.batches) for k, v in host_copy(total).items()}


def init_state(config, task: Task, tx, mesh, sample_batch) -> TrainState:
    """A fresh, replicated state from the seed and a sample batch (only its shapes matter)."""
    key = replicate(jax.random.PRNGKey(int(config.seed)), mesh)

    def build(k, batch):
        return create_state(task.init_variables(jax.random.fold_in(k, 0), batch), tx, int(config.seed))

    return jax.jit(build, out_shardings=replicated(mesh))(key, sample_batch)


TRAIN_OUTPUTS = (configs.CONFIG_FILENAME, run_logging.METRICS_FILENAME, run_logging.ENVIRONMENT_FILENAME,
                 "checkpoints", BEST_FOLDER, "events", "plots")  # what train() writes in WORKDIR


def is_training_config(data) -> bool:
    """A config.json that `scemos train` wrote (a resolved config: a task and a step count)."""
    return isinstance(data, dict) and isinstance(data.get("task"), str) and "total_steps" in data


def check_workdir_config(workdir: pathlib.Path, config: ml_collections.ConfigDict, force: bool) -> None:
    """A workdir remembers its config; resuming with another one is refused unless forced.

    A folder that is not a training workdir scemos made (a config.json it did not write, or its
    other outputs without one) is refused: training would overwrite those files. A workdir whose
    run never saved a checkpoint (a start that failed) takes the new config: nothing was trained.
    """
    path = workdir / configs.CONFIG_FILENAME
    if not path.exists():
        folder_safety.refuse_overwrite([workdir / n for n in TRAIN_OUTPUTS], ours=False,
                                       what="a training workdir", where=str(workdir))
        return
    if not is_training_config(folder_safety.read_json_object(path)):
        raise folder_safety.UnsafeOutput(f"{path}: is not a config that scemos train wrote, so {workdir} is not a "
                                         f"training workdir; {folder_safety.PICK_ANOTHER} for --workdir")
    old = configs.config_from_workdir(workdir)
    diff = configs.config_differences(old, config)
    if diff and not force:
        if not saved_steps(workdir):
            print(f"{workdir}: its earlier run saved no checkpoint; starting afresh with this config",
                  file=sys.stderr, flush=True)
            return
        shown = ", ".join(diff[:8]) + (" ..." if len(diff) > 8 else "")
        raise ScemosError(f"{workdir} was trained with a different config (differs in: {shown}); "
                          "use another --workdir, or --force to continue with the new config")


def train(config: ml_collections.ConfigDict, workdir, task: Task, *,
          devices: Sequence[jax.Device] | None = None, force: bool = False,
          progress: bool = True) -> TrainState:
    """Train `task` for `config.total_steps` updates in `workdir`, resuming if it holds checkpoints.

    One process trains in a workdir at a time (folder_safety.folder_lock): a second is refused.
    """
    configs.validate_config(config)  # what load_config checks, for configs built in Python too
    keep = int(config.keep_checkpoints)
    workdir = pathlib.Path(workdir)
    is_main = jax.process_index() == 0
    # Process 0 holds the workdir; the others of a multi-host run write only their checkpoint shards.
    with folder_safety.folder_lock(workdir) if is_main else contextlib.nullcontext():
        workdir.mkdir(parents=True, exist_ok=True)
        check_workdir_config(workdir, config, force)
        return _train(config, workdir, task, keep, devices, progress, is_main)


def _train(config, workdir: pathlib.Path, task: Task, keep: int, devices, progress: bool,
           is_main: bool) -> TrainState:
    config_json = configs.config_to_json(config)

    total = int(config.total_steps)
    log_every, ckpt_every = max(int(config.log_every), 1), max(int(config.checkpoint_every), 1)
    mesh = make_mesh(devices)
    data_iter = task.make_data(config, local_batch_size(int(config.batch_size), mesh),
                               jax.process_index(), jax.process_count())
    # The first batch fixes the shapes for initialisation; rewind so training still sees it.
    before = data_iter.get_state()
    sample = shard_batch(next(data_iter), mesh)
    data_iter.set_state(before)

    schedule = learning_rate_schedule(config.optimizer, total)
    modules = trained_modules(config)
    tx = training_optimizer(config)
    state = init_state(config, task, tx, mesh, sample)
    if config.get("init_from", ""):  # a checkpoint of this run, resumed below, still wins
        state = replicate(finetune.load_initial(host_copy(state), config.init_from), mesh)
    if is_main:  # only now that the data and the model built: a failed start leaves no config behind
        configs.save_config(config, workdir)
    checkpointer = Checkpointer(workdir, keep, asynchronous=bool(config.get("checkpoint_async", False)))
    restored = checkpointer.resume(abstract_like(state), data_iter)
    if restored is not None:
        state = restored
    start = int(host_copy(state.step))
    if restored is not None and is_main:
        print(f"resuming from step {start}", flush=True)

    logger = run_logging.MetricsLogger(workdir, resume_step=start)
    logger.write_environment(mesh)
    train_step = make_train_step(task, tx, schedule, mesh, train_extra=not modules)
    rng = replicate(host_copy(state.rng), mesh)  # a separate buffer: the state's own is donated
    plot_each = bool(config.get("plot_every_checkpoint", True))
    eval_every = int(config.get("eval_every", 0) or 0)
    validation, best, best_checkpointer = None, math.inf, None
    if eval_every:
        if task.eval_fn is None or task.make_eval_data is None:
            raise ScemosError(f"eval_every: the {task.name} task has no validation loss; set eval_every=0")
        validation = Validation(task, config, mesh)
        # Up to the resumed step, read alike by every process (process 0 may not have truncated the rest yet).
        best = min((r["val_loss"] for r in run_logging.read_metrics(workdir)
                    if isinstance(r.get("val_loss"), float) and int(r["step"]) <= start), default=math.inf)
        best_checkpointer = Checkpointer(workdir, 1, folder=BEST_FOLDER)

    bar = tqdm(total=total, initial=start, unit="step", dynamic_ncols=True,
               disable=not (progress and is_main), file=sys.stderr)
    interval = MetricsInterval(start)
    try:
        for step in range(start + 1, total + 1):
            try:
                batch = next(data_iter)
            except StopIteration:
                raise ScemosError(f"the {task.name} data stream ended at step {step}; it must repeat") from None
            state, metrics = train_step(state, shard_batch(batch, mesh), rng)
            interval.add(metrics)  # stays on the device: no host sync between steps
            bar.update(1)
            saving = step % ckpt_every == 0 or step == total
            evaluating = validation is not None and (step % eval_every == 0 or step == total)
            if not (saving or evaluating or step % log_every == 0):
                continue
            # An interval ends at every log and every checkpoint step, so a resumed run averages over
            # the same steps as an uninterrupted one.
            mean, first = interval.fetch(step)
            loss = float(mean["loss"])
            if evaluating and math.isfinite(loss):
                mean.update(validation.run(state, rng))
            logger.log(step, mean)
            if not math.isfinite(loss):
                last = checkpointer.latest_step()
                where = f"step {last} in {checkpointer.directory}" if last is not None else "none"
                when = f"at step {step}" if first == step else f"in steps {first}-{step}"
                raise TrainingDiverged(f"loss is {loss} {when}; stopped without saving "
                                       f"(last good checkpoint: {where})")
            bar.set_postfix(loss=f"{loss:.4g}", refresh=False)
            if evaluating and mean["val_loss"] < best:
                if not bool(host_copy(all_finite(state))):
                    raise TrainingDiverged(f"the train state holds NaN/inf after step {step}; stopped without saving")
                best = mean["val_loss"]
                best_checkpointer.save(state, data_iter, config_json)
            if saving:
                if not bool(host_copy(all_finite(state))):
                    raise TrainingDiverged(f"the train state holds NaN/inf after step {step} (loss {loss}); "
                                           "stopped without saving")
                checkpointer.save(state, data_iter, config_json)
                logger.flush()
                if is_main:
                    bar.write(f"checkpoint saved at step {step}")
                    if plot_each:
                        run_logging.plot_metrics(workdir)
    finally:
        bar.close()
        logger.close()
        checkpointer.close()
        if best_checkpointer is not None:
            best_checkpointer.close()
    run_logging.plot_metrics(workdir)
    return state
