"""Checkpoints with orbax, the one module that opens them: training saves and resumes, every reader
(generation, evaluation, tokenizing) restores a trained model's variables through `restore_model`.

Layout: WORKDIR/checkpoints/<step>/{state, data, meta}, and with validation (eval_every > 0)
WORKDIR/checkpoints_best/<step>/ (the state of the lowest validation loss; readers load it with
`which="best"`, the newest otherwise). `meta` holds the step, a SHA-256 digest of
the state's bytes and the config, so a truncated or garbled checkpoint is detected on every restore:
training moves it aside (to WORKDIR/checkpoints/corrupted-<step>) and resumes from the previous one;
readers skip to the previous one and say so.
"""

from __future__ import annotations

import hashlib
import json
import logging
import pathlib
import sys
from typing import Any

import grain
import jax
import numpy as np
import orbax.checkpoint as ocp

from scemos_jax import configs, folder_safety
from scemos_jax.errors import DataError, ScemosError
from scemos_jax.train.state import TrainState, create_state, host_copy

CHECKPOINTS = "checkpoints"  # WORKDIR/checkpoints/<step>
BEST_FOLDER = "checkpoints_best"  # WORKDIR/checkpoints_best/<step>: the lowest validation loss so far
WHICH = {"latest": CHECKPOINTS, "best": BEST_FOLDER}  # what a reader may ask for -> its folder
ITEMS = ("state", "data", "meta")


def state_digest(state: TrainState) -> str:
    """SHA-256 over every leaf's path, dtype, shape and bytes (identical on every process)."""
    h = hashlib.sha256()
    leaves = jax.tree_util.tree_flatten_with_path(host_copy(state))[0]
    for path, leaf in leaves:
        arr = np.ascontiguousarray(leaf)
        h.update(f"{jax.tree_util.keystr(path)}|{arr.dtype}|{arr.shape}".encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def saved_steps(workdir: str | pathlib.Path, which: str = "latest") -> list[int]:
    """Steps of the checkpoints in WORKDIR/checkpoints (`which="best"`: checkpoints_best), orbax's
    `<step>` folders, without opening them."""
    folder = pathlib.Path(workdir) / WHICH[which]
    if not folder.is_dir():
        return []
    return sorted(int(p.name) for p in folder.iterdir() if p.name.isdigit() and p.is_dir())


class _DropMessage(logging.Filter):
    def __init__(self, prefix: str):
        super().__init__()
        self.prefix = prefix

    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith(self.prefix)


def _open_manager(directory: pathlib.Path, *, read_only: bool, keep: int | None = None,
                  asynchronous: bool = False) -> ocp.CheckpointManager:
    if read_only:
        # Never writes. Options that read_only would override are set to agree with it, and orbax's
        # notice that the folder is read only (logged on every open) is dropped: generate and
        # evaluate open several workdirs per run, and the notice is no news.
        options = ocp.CheckpointManagerOptions(read_only=True, create=False, save_interval_steps=0)
        absl_logger, quiet = logging.getLogger("absl"), _DropMessage("Given directory is read only")
        absl_logger.addFilter(quiet)
        try:
            return ocp.CheckpointManager(directory, item_names=ITEMS, options=options)
        finally:
            absl_logger.removeFilter(quiet)
    options = ocp.CheckpointManagerOptions(
        max_to_keep=keep,
        create=True,
        # Synchronous: a checkpoint is complete when save() returns. Asynchronous: save() returns
        # once the state is copied to the host and the files are written while training goes on;
        # orbax makes a checkpoint visible only when it is whole, so a kill loses at most that one.
        enable_async_checkpointing=asynchronous,
        cleanup_tmp_directories=True,  # leftovers of a killed save
    )
    return ocp.CheckpointManager(directory, options=options, item_names=ITEMS)


def _read_state(manager: ocp.CheckpointManager, step: int, abstract_state: TrainState) -> tuple[TrainState, dict]:
    """(state, meta) of checkpoint `step`; ValueError when its step or digest disagrees with its meta."""
    restored = manager.restore(step, args=ocp.args.Composite(
        state=ocp.args.StandardRestore(abstract_state), meta=ocp.args.JsonRestore()))
    state, meta = restored["state"], restored["meta"]
    if int(meta["step"]) != step or int(jax.device_get(state.step)) != step:
        raise ValueError(f"step mismatch (meta {meta['step']}, state {int(state.step)})")
    if state_digest(state) != meta["digest"]:
        raise ValueError("state digest mismatch (garbled bytes)")
    return state, meta


def _reason(exc: Exception) -> str:
    return f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"


class Checkpointer:
    """Training's side: saves every call (the loop decides when), keeps the newest `keep`, resumes
    from the newest good one."""

    def __init__(self, workdir: str | pathlib.Path, keep: int, asynchronous: bool = False,
                 folder: str = CHECKPOINTS):
        self.directory = pathlib.Path(workdir).resolve() / folder
        if int(keep) < 1:  # orbax would delete every checkpoint, the trained model with them
            raise ScemosError(f"keep_checkpoints must be >= 1 (the newest checkpoint is the trained model), got {keep}")
        self.keep, self.asynchronous = int(keep), bool(asynchronous)
        self._manager = self._open()

    def _open(self) -> ocp.CheckpointManager:
        return _open_manager(self.directory, read_only=False, keep=self.keep, asynchronous=self.asynchronous)

    def all_steps(self) -> list[int]:
        return sorted(self._manager.all_steps())

    def latest_step(self) -> int | None:
        steps = self.all_steps()
        return steps[-1] if steps else None

    def _require_process_count(self, step: int) -> None:
        """The data stream's position is saved per process (grain's data/process_<i>-of-<n>.json), so
        a run resumes with the process count that saved it; the model state alone restores anywhere."""
        files = (self.directory / str(step) / "data").glob("process_*-of-*.json")
        counts = {int(p.stem.rsplit("-of-", 1)[1]) for p in files if p.stem.rsplit("-of-", 1)[1].isdigit()}
        if counts and jax.process_count() not in counts:
            saved = max(counts)
            raise ScemosError(f"{self.directory / str(step)}: saved by {saved} processes, resumed by "
                              f"{jax.process_count()}; resume it with {saved} (--num-processes {saved}) or "
                              "train afresh in another workdir (its model restores in any process count)")

    def save(self, state: TrainState, data_iterator, config_json: str) -> int:
        step = int(jax.device_get(state.step))
        meta = {"step": step, "digest": state_digest(state), "config": json.loads(config_json)}
        self._manager.save(
            step,
            args=ocp.args.Composite(
                state=ocp.args.StandardSave(state),
                data=grain.checkpoint.CheckpointSave(data_iterator),
                meta=ocp.args.JsonSave(meta),
            ),
            force=True,
        )
        if not self.asynchronous:
            self._manager.wait_until_finished()
        return step

    def _resume_step(self, step: int, abstract_state: TrainState, data_iterator) -> TrainState:
        state, _ = _read_state(self._manager, step, abstract_state)
        self._manager.restore(step, args=ocp.args.Composite(
            data=grain.checkpoint.CheckpointRestore(data_iterator)))
        return state

    def resume(self, abstract_state: TrainState, data_iterator) -> TrainState | None:
        """The newest checkpoint that reads back intact (None when there is none); restores the
        data iterator in place. Unreadable ones newer than it are reported on stderr and moved
        aside. When none reads back, nothing is moved (the likeliest cause is then a model config
        that no longer matches the checkpoints, not corruption) and the error gives the reason."""
        steps = self.all_steps()
        if steps:
            self._require_process_count(steps[-1])
        bad: list[tuple[int, str]] = []
        result = None
        for step in reversed(steps):
            try:
                result = self._resume_step(step, abstract_state, data_iterator)
                break
            except Exception as exc:  # orbax/tensorstore raise many types for a damaged checkpoint
                reason = _reason(exc)
                print(f"checkpoint at step {step} in {self.directory} is corrupted ({reason}); "
                      "falling back to the previous one", file=sys.stderr, flush=True)
                bad.append((step, reason))
        if result is None and steps:
            raise ScemosError(f"every checkpoint in {self.directory} failed to restore (steps {steps}; newest: "
                              f"{bad[0][1]}): they are corrupted or were written for another model config; "
                              "move the folder away to start afresh")
        if bad:
            self._move_aside([step for step, _ in bad])
        return result

    def _move_aside(self, steps: list[int]) -> None:
        # Moved, not deleted: a person may want to inspect it; a later save may reuse the step number,
        # and an earlier corrupted copy of the same step keeps its own name.
        if jax.process_index() == 0:
            for step in steps:
                src = self.directory / str(step)
                if src.exists():
                    src.rename(folder_safety.free_name(self.directory / f"corrupted-{step}"))
        if jax.process_count() > 1:
            from jax.experimental import multihost_utils
            multihost_utils.sync_global_devices("scemos_checkpoint_move_aside")
        self._manager.close()
        self._manager = self._open()

    def close(self) -> None:
        self._manager.wait_until_finished()  # an asynchronous save in flight completes first
        self._manager.close()


def abstract_like(state: Any) -> Any:
    """Shape/dtype/sharding of every leaf, the restore target."""
    return jax.tree.map(ocp.utils.to_shape_dtype_struct, state)


# ------------------------------------------------------------------------------------- readers


def _checkpoint_dir(workdir: pathlib.Path, which: str) -> tuple[pathlib.Path, list[int]]:
    """WORKDIR/checkpoints ("latest") or WORKDIR/checkpoints_best ("best") and its steps; DataError
    when it holds none."""
    if which not in WHICH:
        raise ScemosError(f"checkpoint must be one of {', '.join(WHICH)}, got {which!r}")
    folder = workdir / WHICH[which]
    steps = saved_steps(workdir, which)
    if not steps and which == "best":
        raise DataError(f"{folder}: no best checkpoint (a run keeps one only when it validates, eval_every > 0): "
                        "use the latest checkpoint, or train with --config.eval_every=N")
    if not steps:
        raise DataError(f"{folder}: no checkpoints (train this model first: scemos train --config ... --workdir {workdir})")
    return folder, steps


def checkpoint_identity(train_workdir: str | pathlib.Path, which: str = "latest") -> tuple[int, str]:
    """(step, state digest) of the newest checkpoint of a train workdir (`which="best"`: its best
    one), from its meta alone (cheap: no state is read). `restore_model(..., step=step, which=which)`
    then checks the state against that digest."""
    folder, steps = _checkpoint_dir(pathlib.Path(train_workdir).resolve(), which)
    manager = _open_manager(folder, read_only=True)
    try:
        meta = manager.restore(steps[-1], args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
    except Exception as exc:  # a damaged meta file
        raise DataError(f"{folder / str(steps[-1])}: its meta does not read back ({_reason(exc)})") from None
    finally:
        manager.close()
    return steps[-1], str(meta["digest"])


def _abstract_state(config) -> TrainState:
    """Shapes and dtypes of the train state `config` trains, without compiling or running the init,
    placed on this process's first device: a checkpoint saved across several processes (another
    device topology) restores only onto an explicit sharding."""
    from scemos_jax.train.optim import training_optimizer
    from scemos_jax.train.tasks import get_task

    task = get_task(config)
    tx = training_optimizer(config)
    batch = {k: np.zeros((1,) + tuple(e[0]), np.dtype(e[1])) for k, e in task.batch_spec.items()}
    shapes = jax.eval_shape(lambda: create_state(task.init_variables(jax.random.PRNGKey(0), batch), tx, 0))
    device = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
    return jax.tree.map(lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=device), shapes)


def restore_model(train_workdir: str | pathlib.Path, *, expected_task: str | None = None,
                  step: int | None = None, which: str = "latest") -> tuple[Any, dict]:
    """(config, variables {"params", other collections ...}) of a `scemos train` workdir.

    The state is read against the model its `config.json` describes and its digest checked. With
    `step=None` the newest intact checkpoint is used (a newer unreadable one is named on stderr,
    never skipped silently); with `step=N` exactly that one, or a DataError. `which="best"` reads
    checkpoints_best/ (the lowest validation loss) instead of checkpoints/. Nothing is written.
    """
    workdir = pathlib.Path(train_workdir).resolve()
    if not (workdir / configs.CONFIG_FILENAME).is_file():
        raise DataError(f"{workdir / configs.CONFIG_FILENAME}: missing (not a trained workdir)")
    config = configs.config_from_workdir(workdir)
    if expected_task and config.get("task") != expected_task:
        raise DataError(f"{workdir}: config.task is {config.get('task')!r}, expected {expected_task!r}")
    folder, steps = _checkpoint_dir(workdir, which)
    if step is not None:
        if int(step) not in steps:
            raise DataError(f"{folder}: no checkpoint at step {step} (steps {steps})")
        steps = [int(step)]
    abstract = _abstract_state(config)
    manager = _open_manager(folder, read_only=True)
    problems = []
    try:
        for s in reversed(steps):
            try:
                state, _ = _read_state(manager, s, abstract)
            except Exception as exc:  # any read failure: try the previous checkpoint
                problems.append(f"step {s}: {_reason(exc)}")
                continue
            if problems:
                print(f"{folder}: using step {s}; newer checkpoints unreadable ({'; '.join(problems)})",
                      file=sys.stderr)
            return config, state.variables
    finally:
        manager.close()
    raise DataError(f"{folder}: no checkpoint reads back intact ({'; '.join(problems)})")
