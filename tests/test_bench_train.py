"""`scemos bench train`: one record with the bare step and the real loop side by side (shapes and
bookkeeping only; no timed assertions)."""

from __future__ import annotations

import json
import math
import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import train_toy  # noqa: E402


@pytest.fixture
def toy_task(monkeypatch):
    """The toy task under its name, so that the benchmark builds it from a config as it does a model."""
    from scemos_jax.train import tasks

    monkeypatch.setitem(tasks.TASK_MODULES, "toy", "train_toy")
    train_toy.skip_plots(monkeypatch)
    return train_toy.toy_config(eval_every=2)  # the benchmark turns validation off in its loop


def test_bench_train_reports_the_loop_beside_the_bare_step(toy_task, capsys):
    from scemos_jax.bench import train as bench_train

    record = bench_train.measure(toy_task, repeats=2)
    json.dumps(record)  # one JSON line
    assert capsys.readouterr().out == ""  # the loop's progress lines do not mix with the JSON
    steps = 2 * bench_train.STEPS_PER_REPEAT
    assert record["loop_steps"] == steps and record["loop_data"] == "random"  # no data.root
    assert len(record["step_s_all"]) == 2
    for kind in ("step", "loop"):
        s = record[f"{kind}_s"] if kind == "step" else record["loop_step_s"]
        assert math.isfinite(s) and s > 0
        assert record[f"{kind}_steps_per_s"] == pytest.approx(1 / s)
        assert record[f"{kind}_samples_per_s"] == pytest.approx(toy_task.batch_size / s)
    mean_step = sum(record["step_s_all"]) / 2
    assert record["loop_over_step"] == pytest.approx(mean_step / record["loop_step_s"])


def test_the_loop_is_timed_between_two_logs_after_the_compiling_interval(toy_task, monkeypatch):
    """2·steps + 1 updates, one log every `steps`: the updates timed are steps+1 .. 2·steps, and the
    clock reads the data stream of the loop that `scemos train` runs (train.loop.train)."""
    from scemos_jax.bench import train as bench_train
    from scemos_jax.train import loop

    seen = {}
    real_train = loop.train

    def spy(config, workdir, task, **kw):
        state = real_train(config, workdir, task, **kw)
        seen.update(total=int(config.total_steps), log_every=int(config.log_every), eval_every=int(config.eval_every),
                    step=int(state.step), logs=[r["step"] for r in loop.run_logging.read_metrics(workdir)])
        return state

    monkeypatch.setattr(loop, "train", spy)
    record = bench_train.measure_loop(toy_task, 3)
    assert seen == {"total": 7, "log_every": 3, "eval_every": 0, "step": 7, "logs": [3, 6, 7]}
    assert record["loop_steps"] == 3 and record["loop_step_s"] > 0
