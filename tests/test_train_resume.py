"""Kill-and-resume exactness, corrupted-checkpoint fallback and the NaN guard of the training loop."""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time

import pytest

from scemos_jax.errors import ScemosError
from scemos_jax.train.checkpoint import Checkpointer, saved_steps
from scemos_jax.train.logging import read_metrics
from scemos_jax.train.loop import TrainingDiverged, train

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import train_toy  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "tests" / "train_toy.py"
PYTHON = sys.executable


def _digest(workdir, step):
    return json.loads((pathlib.Path(workdir) / "checkpoints" / str(step) / "meta" / "metadata").read_text())["digest"]


def _losses(workdir):
    return [(r["step"], r["loss"]) for r in read_metrics(workdir)]


STEPS, GATE_STEP = 10, 8  # checkpoints at 5 and 10; the killed run holds before step 8


def _cmd(workdir, gate, asynchronous=False):
    return ([PYTHON, str(SCRIPT), str(workdir), "--steps", str(STEPS), "--gate", str(gate), "--gate-step", str(GATE_STEP)]
            + (["--async-checkpoints"] if asynchronous else []))


@pytest.mark.multiprocess
@pytest.mark.slow
@pytest.mark.parametrize("asynchronous", [False, True], ids=["sync", "async"])
def test_sigkill_and_rerun_matches_uninterrupted_run(tmp_path, asynchronous):
    gate = tmp_path / "gate"
    # One compilation cache for the three processes: the rerun loads what the first two compiled.
    env = train_toy.subprocess_env(tmp_path / "jax_cache")
    # The reference run has its gate open; the other one blocks before step 8 until it is killed.
    open_gate = tmp_path / "open_gate"
    open_gate.touch()
    ref = subprocess.Popen(_cmd(tmp_path / "ref", open_gate, asynchronous), env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    killed = subprocess.Popen(_cmd(tmp_path / "run", gate, asynchronous), env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    # An asynchronous save may still be writing when step 7 is logged: a kill then loses it (orbax
    # shows a checkpoint only once whole), so wait for step 5's folder too.
    while time.time() < deadline and not (any(r["step"] == GATE_STEP - 1 for r in read_metrics(tmp_path / "run"))
                                          and 5 in saved_steps(tmp_path / "run")):
        assert killed.poll() is None, killed.communicate()
        time.sleep(0.1)
    os.kill(killed.pid, signal.SIGKILL)
    killed.wait()
    assert killed.returncode == -signal.SIGKILL
    assert max(r["step"] for r in read_metrics(tmp_path / "run")) == GATE_STEP - 1  # past the step-5 checkpoint
    gate.touch()
    rerun = subprocess.run(_cmd(tmp_path / "run", gate, asynchronous), env=env, capture_output=True, text=True, timeout=120)
    assert rerun.returncode == 0, rerun.stderr
    assert "resuming from step 5" in rerun.stdout
    out, err = ref.communicate(timeout=120)
    assert ref.returncode == 0, err
    assert _digest(tmp_path / "run", STEPS) == _digest(tmp_path / "ref", STEPS)  # bit-identical state
    assert _losses(tmp_path / "run") == _losses(tmp_path / "ref")
    assert [s for s, _ in _losses(tmp_path / "run")] == list(range(1, STEPS + 1))


@pytest.fixture(scope="session")
def trained_10(tmp_path_factory):
    """A toy run of 10 steps with checkpoints at 5 and 10."""
    workdir = tmp_path_factory.mktemp("toy10")
    config = train_toy.toy_config(total_steps=10)
    train(config, workdir, train_toy.make_task(config), progress=False)
    return workdir


def _garble(path: pathlib.Path):
    data = bytearray(path.read_bytes())
    for i in range(0, len(data), 7):
        data[i] ^= 0x5A
    path.write_bytes(bytes(data))


def _truncate(path: pathlib.Path):
    path.write_bytes(path.read_bytes()[: max(len(path.read_bytes()) // 3, 1)])


@pytest.mark.parametrize("damage", [_garble, _truncate], ids=["garbled", "truncated"])
def test_corrupted_latest_checkpoint_falls_back_to_previous(trained_10, tmp_path, capfd, damage):
    workdir = tmp_path / "w"
    shutil.copytree(trained_10, workdir)
    files = [p for p in (workdir / "checkpoints" / "10" / "state").rglob("*") if p.is_file() and p.stat().st_size > 64]
    assert files
    for p in files:
        damage(p)
    config = train_toy.toy_config(total_steps=10)
    train(config, workdir, train_toy.make_task(config), progress=False)
    captured = capfd.readouterr()
    assert "checkpoint at step 10" in captured.err and "corrupted" in captured.err
    assert "resuming from step 5" in captured.out
    assert (workdir / "checkpoints" / "corrupted-10").is_dir()
    # Steps 6..10 are recomputed from the step-5 checkpoint and land on the same state.
    assert _digest(workdir, 10) == _digest(trained_10, 10)
    assert _losses(workdir) == _losses(trained_10)


def test_nan_loss_stops_with_step_and_keeps_good_checkpoint(tmp_path):
    config = train_toy.toy_config(total_steps=20, **{"data.nan_step": 10})
    with pytest.raises(TrainingDiverged, match=r"loss is nan at step 10.*last good checkpoint: step 5"):
        train(config, tmp_path, train_toy.make_task(config), progress=False)
    assert Checkpointer(tmp_path, 3).all_steps() == [5]  # step 10 (a checkpoint step) was not written
    records = read_metrics(tmp_path)
    assert records[-1]["step"] == 10 and records[-1]["loss"] == "nan"
    assert isinstance(TrainingDiverged("x"), ScemosError)  # the CLI turns it into exit code 2


def test_every_checkpoint_corrupted_is_an_error(trained_10, tmp_path):
    workdir = tmp_path / "w"
    shutil.copytree(trained_10, workdir)
    for step in (5, 10):
        for p in (workdir / "checkpoints" / str(step) / "state").rglob("*"):
            if p.is_file() and p.stat().st_size > 64:
                _truncate(p)
    config = train_toy.toy_config(total_steps=10)
    with pytest.raises(ScemosError, match="every checkpoint"):
        train(config, workdir, train_toy.make_task(config), progress=False)
