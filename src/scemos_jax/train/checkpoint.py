"""Checkpoints with orbax: the train state, the data iterator's state and the resolved config.

Layout: WORKDIR/checkpoints/<step>/{state, data, meta}. `meta` holds the step, a SHA-256 digest of
the state's bytes and the config, so a truncated or garbled checkpoint is detected on restore and
the previous one used instead (the bad one is moved aside to WORKDIR/checkpoints/corrupted-<step>).
"""

from __future__ import annotations

import hashlib
import json
import pathlib
import sys
from typing import Any

import grain
import jax
import numpy as np
import orbax.checkpoint as ocp

from scemos_jax import folder_safety
from scemos_jax.errors import ScemosError
from scemos_jax.train.state import TrainState, host_copy


def state_digest(state: TrainState) -> str:
    """SHA-256 over every leaf's path, dtype, shape and bytes (identical on every process)."""
    h = hashlib.sha256()
    leaves = jax.tree_util.tree_flatten_with_path(host_copy(state))[0]
    for path, leaf in leaves:
        arr = np.ascontiguousarray(leaf)
        h.update(f"{jax.tree_util.keystr(path)}|{arr.dtype}|{arr.shape}".encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def saved_steps(workdir: str | pathlib.Path) -> list[int]:
    """Steps of the checkpoints in WORKDIR/checkpoints (orbax's `<step>` folders), without opening them."""
    folder = pathlib.Path(workdir) / "checkpoints"
    if not folder.is_dir():
        return []
    return sorted(int(p.name) for p in folder.iterdir() if p.name.isdigit() and p.is_dir())


class Checkpointer:
    """Saves every call (the loop decides when), keeps the newest `keep`, restores the newest good one."""

    def __init__(self, workdir: str | pathlib.Path, keep: int, asynchronous: bool = False,
                 folder: str = "checkpoints"):
        self.directory = pathlib.Path(workdir).resolve() / folder
        if int(keep) < 1:  # orbax would delete every checkpoint, the trained model with them
            raise ScemosError(f"keep_checkpoints must be >= 1 (the newest checkpoint is the trained model), got {keep}")
        self.keep, self.asynchronous = int(keep), bool(asynchronous)
        self._manager = self._open()

    def _open(self) -> ocp.CheckpointManager:
        options = ocp.CheckpointManagerOptions(
            max_to_keep=self.keep,
            create=True,
            # Synchronous: a checkpoint is complete when save() returns. Asynchronous: save() returns
            # once the state is copied to the host and the files are written while training goes on;
            # orbax makes a checkpoint visible only when it is whole, so a kill loses at most that one.
            enable_async_checkpointing=self.asynchronous,
            cleanup_tmp_directories=True,  # leftovers of a killed save
        )
        return ocp.CheckpointManager(self.directory, options=options,
                                     item_names=("state", "data", "meta"))

    def all_steps(self) -> list[int]:
        return sorted(self._manager.all_steps())

    def latest_step(self) -> int | None:
        steps = self.all_steps()
        return steps[-1] if steps else None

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

    def _restore_step(self, step: int, abstract_state: TrainState, data_iterator) -> TrainState:
        restored = self._manager.restore(step, args=ocp.args.Composite(
            state=ocp.args.StandardRestore(abstract_state), meta=ocp.args.JsonRestore()))
        state, meta = restored["state"], restored["meta"]
        if int(meta["step"]) != step or int(jax.device_get(state.step)) != step:
            raise ValueError(f"step mismatch (meta {meta['step']}, state {int(state.step)})")
        if state_digest(state) != meta["digest"]:
            raise ValueError("state digest mismatch (garbled bytes)")
        self._manager.restore(step, args=ocp.args.Composite(
            data=grain.checkpoint.CheckpointRestore(data_iterator)))
        return state

    def restore_latest(self, abstract_state: TrainState, data_iterator) -> TrainState | None:
        """The newest checkpoint that reads back intact (None when there is none); restores the
        data iterator in place. Unreadable ones newer than it are reported on stderr and moved
        aside. When none reads back, nothing is moved (the likeliest cause is then a model config
        that no longer matches the checkpoints, not corruption) and the error gives the reason."""
        steps = self.all_steps()
        bad: list[tuple[int, str]] = []
        result = None
        for step in reversed(steps):
            try:
                result = self._restore_step(step, abstract_state, data_iterator)
                break
            except Exception as exc:  # orbax/tensorstore raise many types for a damaged checkpoint
                reason = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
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
