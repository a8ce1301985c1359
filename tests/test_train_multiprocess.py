"""Multi-host training through the real `scemos train` command: two local processes joined by
`jax.distributed` (--coordinator/--num-processes/--process-id) train the tiny tokenizer on a real
prepared dataset and log the losses of a one-process run of the same global batch; their
checkpoint restores in one process. Plus the flag checks and the pipeline's one-process stages.

The layout that makes the runs comparable: each host reads its own shard of the records
(`records[i::2]`, shuffled on its own), so in general the two runs see the same records in other
batches. Here the train split has exactly `batch_size` windows (6: with `window_stride` 1000 each
of its three long sequences gives its first and its last window), so every batch of either run is
the whole split, in some order; the losses are means over rows and the codebook's EMA update sums
over them, so order only moves the last float bits. The one thing that depends on row order, the
dead-code reset (which picks random rows), is switched off with `model.dead_fraction = 0`.
"""

from __future__ import annotations

import json
import pathlib
import socket
import subprocess
import sys

import numpy as np
import pytest

from pipeline_fixtures import tiny_config, write_long_dataset
from scemos_jax.cli import main as cli_main
from scemos_jax.errors import ScemosError
from scemos_jax.train import distributed
from scemos_jax.train.logging import read_metrics

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import train_toy  # noqa: E402

STEPS = 3
OVERRIDES = ["--config.data.window_stride=1000", "--config.batch_size=6", f"--config.total_steps={STEPS}",
             f"--config.checkpoint_every={STEPS}", "--config.model.dead_fraction=0"]
# `python -m scemos_jax` minus two costs the comparison does not look at (seconds of CPU per process
# on a 2-core machine): tensorboardX's import of torch, and drawing the PNG curves (test_train_logs.py
# checks those).
SCEMOS = ("import sys; sys.modules['torch'] = None; from scemos_jax.train import logging; "
          "logging.plot_metrics = lambda workdir: []; from scemos_jax.cli import main; sys.exit(main(sys.argv[1:]))")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from scemos_jax.features.prepare import prepare

    from scemos_jax.train import input_pipeline

    root = write_long_dataset(tmp_path_factory.mktemp("multiprocess") / "long")
    config = tiny_config("tokenizer", root, *OVERRIDES)
    prepare(config, workers=1, progress=False, log=lambda _: None)
    records, _ = input_pipeline.make_source(config, "tokenizer", "train")
    assert len(records) == config.batch_size == 6  # the layout the comparison rests on (module docstring)
    return root


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _train_argv(root: str, workdir: pathlib.Path) -> list[str]:
    return [sys.executable, "-c", SCEMOS, "train", "--config", "tokenizer:tiny", "--workdir", str(workdir),
            "--no-progress", f"--config.data.root={root}", *OVERRIDES]


@pytest.mark.multiprocess
@pytest.mark.slow
def test_two_processes_of_scemos_train_match_one_and_restore_in_one(dataset, tmp_path):
    env = train_toy.subprocess_env()  # CPU, one device per process
    coordinator = f"127.0.0.1:{_free_port()}"
    multi, single = tmp_path / "multi", tmp_path / "single"
    procs = [subprocess.Popen(_train_argv(dataset, multi) + ["--coordinator", coordinator, "--num-processes", "2",
                                                             "--process-id", str(i)],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(2)]
    one = subprocess.run(_train_argv(dataset, single), env=env, capture_output=True, text=True, timeout=300)
    outputs = [p.communicate(timeout=300) for p in procs]
    for p, (_, err) in zip(procs, outputs):
        assert p.returncode == 0, err[-3000:]
    assert one.returncode == 0, one.stderr[-3000:]
    assert "checkpoint saved" in outputs[0][0] and "checkpoint saved" not in outputs[1][0]  # process 0 reports

    # (a) The same losses, step by step, as one process with the same global batch.
    env_json = json.loads((multi / "environment.json").read_text())
    assert env_json["process_count"] == 2 and env_json["mesh_shape"] == {"data": 2}
    two_proc, one_proc = read_metrics(multi), read_metrics(single)
    assert [r["step"] for r in two_proc] == [r["step"] for r in one_proc] == list(range(1, STEPS + 1))
    for a, b in zip(one_proc, two_proc):
        for key in ("loss", "grad_norm", "perplexity"):
            assert b[key] == pytest.approx(a[key], rel=1e-4), (a["step"], key)
    assert one_proc[-1]["loss"] < one_proc[0]["loss"]  # it trained

    # (b) The two-process checkpoint (one data-stream file per process) restores in this one
    # process through the reader every later stage uses, and holds the parameters the one-process
    # run ended with.
    import jax

    from scemos_jax.train.checkpoint import restore_model

    step_dir = multi / "checkpoints" / str(STEPS)
    assert sorted(p.name for p in (step_dir / "data").glob("process_*.json")) == [
        "process_0-of-2.json", "process_1-of-2.json"]
    _, two_vars = restore_model(multi, expected_task="tokenizer")  # checks the state's digest too
    _, one_vars = restore_model(single, expected_task="tokenizer")
    two_leaves = jax.tree_util.tree_leaves_with_path(two_vars["params"])
    one_leaves = dict(jax.tree_util.tree_leaves_with_path(one_vars["params"]))
    assert len(two_leaves) == len(one_leaves) > 0
    for path, leaf in two_leaves:
        np.testing.assert_allclose(np.asarray(leaf), np.asarray(one_leaves[path]), rtol=1e-3, atol=1e-5,
                                   err_msg=jax.tree_util.keystr(path))

    # Resuming it with another process count is refused in one line: the data stream's position
    # was saved per process.
    from scemos_jax.train.checkpoint import Checkpointer

    with pytest.raises(ScemosError, match=r"saved by 2 processes, resumed by 1; resume it with 2"):
        Checkpointer(multi, 2).resume(None, None)


UNEVEN_VALIDATION = f"""
import argparse, dataclasses, sys
sys.modules.setdefault("torch", None)
sys.path.insert(0, {str(pathlib.Path(__file__).parent)!r})
import numpy as np, train_toy
from scemos_jax.train import distributed
parser = argparse.ArgumentParser()
parser.add_argument("workdir")
distributed.add_arguments(parser)
args = parser.parse_args()
distributed.initialize(args)
from scemos_jax.train.loop import train
train_toy.skip_plots()

def eval_data(config, local, index, count):
    rng = np.random.default_rng(index)
    for _ in range(3 if index == 0 else 2):  # the hosts' val shards differ by one full batch
        yield {{"x": rng.standard_normal((local, train_toy.IN_DIM)).astype(np.float32),
               "y": rng.standard_normal((local, train_toy.OUT_DIM)).astype(np.float32),
               "weight": np.ones(local, np.float32)}}

config = train_toy.toy_config(total_steps=4, checkpoint_every=4, eval_every=2, eval_batches=8)
train(config, args.workdir, dataclasses.replace(train_toy.make_task(config), make_eval_data=eval_data), progress=False)
"""


@pytest.mark.multiprocess
@pytest.mark.slow
def test_validation_with_uneven_host_shards_evaluates_as_many_batches_on_every_process(tmp_path):
    # Each process evaluating its own number of batches would leave one waiting in a collective
    # the other never joins: the run hangs (killed here at the timeout).
    coordinator = f"127.0.0.1:{_free_port()}"
    procs = [subprocess.Popen([sys.executable, "-c", UNEVEN_VALIDATION, str(tmp_path / "w"), "--coordinator",
                               coordinator, "--num-processes", "2", "--process-id", str(i)],
                              env=train_toy.subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for i in range(2)]
    try:
        outputs = [p.communicate(timeout=240) for p in procs]
    finally:
        for p in procs:
            p.kill()
    for p, (_, err) in zip(procs, outputs):
        assert p.returncode == 0, err[-3000:]
    assert [r["step"] for r in read_metrics(tmp_path / "w") if "val_loss" in r] == [2, 4]


@pytest.mark.parametrize("argv, message", [
    (["--process-id", "1"], "--process-id needs --coordinator (or SCEMOS_COORDINATOR) and --num-processes"),
    (["--coordinator", "h:1", "--num-processes", "2"], "--coordinator needs --process-id (or SCEMOS_PROCESS_ID)"),
    (["--coordinator", "h:1", "--num-processes", "2", "--process-id", "2"], "--process-id=2: must be below"),
    (["--coordinator", "host", "--num-processes", "2", "--process-id", "0"], "must be HOST:PORT"),
    (["--coordinator", "h:1", "--num-processes", "two", "--process-id", "0"], "--num-processes='two': must be an integer"),
    (["--distributed", "auto", "--num-processes", "2"], "--distributed auto lets JAX detect the cluster; drop --num-processes"),
    (["--distributed", "slurm"], "the only value is 'auto'"),
])
def test_half_given_or_bad_flags_are_one_line_errors_before_any_work(tmp_path, capfd, argv, message):
    code = cli_main(["train", "--config", "tokenizer:tiny", "--workdir", str(tmp_path / "w"), *argv])
    err = capfd.readouterr().err.strip()
    assert code == 2 and message in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "w").exists()


def test_settings_come_from_flags_or_the_environment():
    import argparse

    parser = argparse.ArgumentParser()
    distributed.add_arguments(parser)
    assert distributed.settings(parser.parse_args([]), {}) is None  # one process: nothing to join
    assert distributed.settings(parser.parse_args(["--distributed", "auto"]), {}) == {}
    environ = {"SCEMOS_COORDINATOR": "10.0.0.1:1234", "SCEMOS_NUM_PROCESSES": "4", "SCEMOS_PROCESS_ID": "3"}
    want = {"coordinator_address": "10.0.0.1:1234", "num_processes": 4, "process_id": 3}
    assert distributed.settings(parser.parse_args([]), environ) == want
    # A flag wins over its variable.
    assert distributed.settings(parser.parse_args(["--process-id", "0"]), environ) == {**want, "process_id": 0}
    assert distributed.settings(parser.parse_args([]), {"SCEMOS_DISTRIBUTED": "auto"}) == {}
    with pytest.raises(ScemosError, match="SCEMOS_PROCESS_ID needs --coordinator"):
        distributed.settings(parser.parse_args([]), {"SCEMOS_PROCESS_ID": "1"})


def test_pipeline_across_processes_runs_only_training_stages(tmp_path, monkeypatch):
    import jax

    from scemos_jax import configs
    from scemos_jax.pipeline import run_pipeline

    root = write_long_dataset(tmp_path / "data")
    config = configs.load_config("experiments/scemos.py:tiny", [f"--config.data.root={root}"])
    monkeypatch.setattr(jax, "process_count", lambda: 2)  # as process 0 of two
    monkeypatch.setattr(distributed, "barrier", lambda name: None)
    with pytest.raises(ScemosError, match=r"stage\(s\) prepare run in one process only: across processes name "
                                          r"training stages with --only \(of tokenizer,planner,refiner,evaluator"):
        run_pipeline(config, tmp_path / "W", only=["prepare", "tokenizer"], progress=False, log=lambda _: None)
    assert not (tmp_path / "W" / configs.CONFIG_FILENAME).exists()  # refused before it wrote anything
