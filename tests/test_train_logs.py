"""Logs and bookkeeping of the training loop: metrics.jsonl, environment.json, events, plots, the
remembered config, the optimiser schedule, the sharding checks and the `scemos train` command."""

from __future__ import annotations

import json
import pathlib
import shutil
import sys

import jax
import numpy as np
import pytest

from scemos_jax.bench._random_batches import random_data
from scemos_jax.cli import main as cli_main
from scemos_jax.configs import load_config
from scemos_jax.errors import ScemosError
from scemos_jax.train.logging import read_metrics, truncate_metrics
from scemos_jax.train.loop import train
from scemos_jax.train.optim import learning_rate_schedule
from scemos_jax.train.sharding import local_batch_size, make_mesh

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import train_toy  # noqa: E402

EXP = pathlib.Path(__file__).resolve().parents[1] / "experiments"


@pytest.fixture(scope="session")
def toy_run(tmp_path_factory):
    workdir = tmp_path_factory.mktemp("toy_logs")
    config = train_toy.toy_config(total_steps=12, log_every=3, checkpoint_every=6, plot_every_checkpoint=True)
    state = train(config, workdir, train_toy.make_task(config), progress=False)
    return workdir, config, state


def test_metrics_jsonl_has_one_record_per_logged_step(toy_run):
    workdir, _, state = toy_run
    records = read_metrics(workdir)
    assert [r["step"] for r in records] == [3, 6, 9, 12]
    for r in records:
        assert {"step", "loss", "mae", "grad_norm", "lr"} <= set(r)
        assert np.isfinite(r["loss"]) and r["lr"] > 0
    assert int(state.step) == 12
    # The EMA "stats" collection was updated by the loss and carried in the state.
    assert float(np.abs(np.asarray(state.extra["stats"]["mean"])).sum()) > 0


def test_logged_metrics_are_the_mean_over_the_interval_and_resume_alike(tmp_path, capsys):
    # Every step logged vs every 4th: the second run's record at a step is the mean of the first's
    # over the steps since its previous record (logs at 4, 6 (a checkpoint), 8, 12, 12 is the end).
    each = train_toy.toy_config(total_steps=12, log_every=1, checkpoint_every=6)
    train(each, tmp_path / "each", train_toy.make_task(each), progress=False)
    per_step = {r["step"]: r for r in read_metrics(tmp_path / "each")}
    sparse = train_toy.toy_config(total_steps=12, log_every=4, checkpoint_every=6)
    train(sparse, tmp_path / "sparse", train_toy.make_task(sparse), progress=False)
    records = read_metrics(tmp_path / "sparse")
    assert [r["step"] for r in records] == [4, 6, 8, 12]
    previous = 0
    for r in records:
        for key in ("loss", "mae", "grad_norm"):
            expected = np.mean([per_step[s][key] for s in range(previous + 1, r["step"] + 1)])
            assert r[key] == pytest.approx(expected, rel=1e-5), (r["step"], key)
        previous = r["step"]
    # As if killed after the checkpoint at 6 and rerun: the same records (intervals end at checkpoints).
    shutil.copytree(tmp_path / "sparse", tmp_path / "resumed")
    shutil.rmtree(tmp_path / "resumed" / "checkpoints" / "12")
    capsys.readouterr()
    train(sparse, tmp_path / "resumed", train_toy.make_task(sparse), progress=False)
    assert "resuming from step 6" in capsys.readouterr().out
    assert read_metrics(tmp_path / "resumed") == records


def test_validation_while_training_logs_the_fixed_set_and_keeps_the_best_state(tmp_path):
    from scemos_jax.train.checkpoint import saved_steps
    from scemos_jax.train.loop import BEST_FOLDER, Validation
    from scemos_jax.train.sharding import make_mesh

    config = train_toy.toy_config(total_steps=12, log_every=3, checkpoint_every=6, eval_every=4, eval_batches=2)
    task = train_toy.make_task(config)
    state = train(config, tmp_path / "w", task, progress=False)
    records = {r["step"]: r for r in read_metrics(tmp_path / "w")}
    assert sorted(records) == [3, 4, 6, 8, 9, 12]  # evaluations end an interval too
    evaluated = {s: r["val_loss"] for s, r in records.items() if "val_loss" in r}
    assert sorted(evaluated) == [4, 8, 12] and all(np.isfinite(v) for v in evaluated.values())
    # The fixed set: 2 full batches of 8 (the padded third is left out); the last figure is the
    # evaluation-mode loss of the final state on exactly them.
    validation = Validation(task, config, make_mesh(None))
    assert len(validation.batches) == 2
    rng = jax.random.PRNGKey(0)
    assert validation.run(state, rng)["val_loss"] == pytest.approx(evaluated[12], rel=1e-6)
    # The best state is kept apart from the newest checkpoints: the step of the lowest loss.
    best_step = min(evaluated, key=evaluated.get)
    assert saved_steps(tmp_path / "w") == [6, 12]  # the newest checkpoints, as without validation
    best_dir = tmp_path / "w" / BEST_FOLDER
    assert sorted(int(p.name) for p in best_dir.iterdir() if p.name.isdigit()) == [best_step]


def test_eval_every_needs_a_task_with_a_validation_loss(tmp_path):
    import dataclasses

    config = train_toy.toy_config(total_steps=2, eval_every=1)
    task = dataclasses.replace(train_toy.make_task(config), eval_fn=None)
    with pytest.raises(ScemosError, match="no validation loss"):
        train(config, tmp_path / "w", task, progress=False)


def test_environment_events_plots_and_config_are_written(toy_run):
    workdir, config, _ = toy_run
    env = json.loads((workdir / "environment.json").read_text())
    assert env["jax_version"] == jax.__version__ and env["backend"] == "cpu"
    assert env["device_count"] == jax.device_count() and env["process_count"] == 1
    assert env["mesh_shape"] == {"data": jax.device_count()}
    from scemos_jax.scene.mitsuba_variant import select_variant

    assert env["mitsuba_variant"] == select_variant(None)  # honours SCEMOS_MITSUBA_VARIANT
    from scemos_jax.provenance import git_commit

    assert env["commit"] == git_commit()  # the code that trained it (None from an installed wheel)
    assert list((workdir / "events").glob("events.out.tfevents.*"))
    png = workdir / "plots" / "loss.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((workdir / "config.json").read_text())["total_steps"] == 12
    assert sorted(int(p.name) for p in (workdir / "checkpoints").iterdir() if p.name.isdigit()) == [6, 12]


def test_rerunning_a_finished_run_does_nothing_and_a_new_config_is_refused(toy_run, capfd):
    workdir, config, _ = toy_run
    before = (workdir / "metrics.jsonl").read_text()
    state = train(config, workdir, train_toy.make_task(config), progress=False)
    assert int(state.step) == 12 and "resuming from step 12" in capfd.readouterr().out
    assert (workdir / "metrics.jsonl").read_text() == before
    other = train_toy.toy_config(total_steps=12, log_every=3, checkpoint_every=6, plot_every_checkpoint=True)
    other.optimizer.lr = 0.5
    with pytest.raises(ScemosError, match="different config.*optimizer.lr.*--force"):
        train(other, workdir, train_toy.make_task(other), progress=False)


def test_truncate_metrics_drops_records_after_the_restored_step(tmp_path):
    lines = [json.dumps({"step": s, "loss": float(s)}) for s in range(1, 8)]
    (tmp_path / "metrics.jsonl").write_text("\n".join(lines) + "\n" + '{"step": 8, "lo')  # torn last line
    assert truncate_metrics(tmp_path, 5) == 3
    assert [r["step"] for r in read_metrics(tmp_path)] == [1, 2, 3, 4, 5]
    assert truncate_metrics(tmp_path, 5) == 0


def test_schedule_warms_up_then_decays():
    c = load_config(f"{EXP}/tokenizer.py:tiny", ["--config.optimizer.warmup_steps=4", "--config.optimizer.lr=1.0"])
    lr = learning_rate_schedule(c.optimizer, total_steps=20)
    values = [float(lr(i)) for i in range(20)]
    assert values[0] == pytest.approx(0.25) and values[4] == pytest.approx(1.0)
    assert all(a <= b + 1e-7 for a, b in zip(values[:4], values[1:5]))
    assert all(a >= b - 1e-7 for a, b in zip(values[4:], values[5:])) and values[-1] < 0.05
    const = load_config(f"{EXP}/tokenizer.py")
    assert float(learning_rate_schedule(const.optimizer, 100)(50)) == pytest.approx(1e-5)
    with pytest.raises(ScemosError, match="decay"):
        learning_rate_schedule(load_config(f"{EXP}/tokenizer.py", ["--config.optimizer.decay=linear"]).optimizer, 10)


def test_batch_must_split_over_devices():
    mesh = make_mesh()
    assert local_batch_size(8 * mesh.devices.size, mesh) == 8 * mesh.devices.size
    if mesh.devices.size > 1:
        with pytest.raises(ScemosError, match="does not split"):
            local_batch_size(mesh.devices.size + 1, mesh)


def test_random_batches_are_deterministic_and_resumable():
    make = random_data({"a": ((3,), np.float32), "t": ((2,), np.int32, 5)}, seed=4)
    it = make(None, 4, 0, 1)
    first = next(it)
    state = it.get_state()
    second = next(it)
    it.set_state(state)
    np.testing.assert_array_equal(next(it)["a"], second["a"])
    assert first["a"].shape == (4, 3) and first["t"].max() < 5
    halves = [next(make(None, 2, p, 2))["a"] for p in range(2)]
    np.testing.assert_array_equal(np.concatenate(halves), first["a"])


def test_scemos_train_with_a_missing_dataset_exits_2(tmp_path, capfd):
    workdir = tmp_path / "w"
    code = cli_main(["train", "--config", f"{EXP}/refiner.py:tiny", "--workdir", str(workdir),
                     "--config.data.root=/no/such/data", "--no-progress"])
    assert code == 2 and "/no/such/data" in capfd.readouterr().err
    assert not workdir.exists()  # refused before touching the workdir


def test_scemos_train_reports_config_errors(tmp_path, capfd):
    assert cli_main(["train", "--config", f"{EXP}/tokenizer.py:tiny", "--workdir", str(tmp_path),
                     "--config.optimizer.lrr=1"]) == 2
    assert "unknown config key 'optimizer.lrr'" in capfd.readouterr().err
    assert cli_main(["train", "--config", f"{EXP}/tokenizer.py:tiny", "--workdir", str(tmp_path)]) == 2
    assert "data.root" in capfd.readouterr().err
