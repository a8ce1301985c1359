"""The best checkpoint by validation loss, chosen for later stages: every reader takes
`which="best"` (checkpoints_best/) beside the default "latest" (checkpoints/)."""

from __future__ import annotations

import pathlib
import sys

import jax
import ml_collections
import numpy as np
import pytest

from scemos_jax.features.token_store import checkpoint_id
from scemos_jax.train.tokens import open_tokens, tokens_dir
from scemos_jax.errors import DataError, ScemosError
from scemos_jax.train.checkpoint import checkpoint_identity, restore_model, saved_steps
from scemos_jax.train.logging import read_metrics
from scemos_jax.train.loop import train

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import train_toy  # noqa: E402


@pytest.fixture(scope="module")
def best_run(tmp_path_factory):
    """A toy run validated every 4 steps; after step 8 it goes on at a learning rate 10^4 times
    higher, so the validation loss at step 12 is far worse and the best state stays at 4 or 8."""
    workdir = tmp_path_factory.mktemp("best") / "w"
    config = train_toy.toy_config(total_steps=8, log_every=4, checkpoint_every=4, eval_every=4, eval_batches=2)
    with pytest.MonkeyPatch.context() as mp:  # a module fixture: the plots come back after it
        train_toy.skip_plots(mp)
        train(config, workdir, train_toy.make_task(config), progress=False)
        config.total_steps, config.optimizer.lr = 12, 30.0
        train(config, workdir, train_toy.make_task(config), progress=False, force=True)
    val = {r["step"]: r["val_loss"] for r in read_metrics(workdir) if "val_loss" in r}
    assert sorted(val) == [4, 8, 12]
    best = min(val, key=val.get)
    assert best != 12, val  # the premise: the best state is not the newest one
    return workdir, best


@pytest.fixture
def toy_registered(monkeypatch):
    from scemos_jax.train import tasks

    monkeypatch.setitem(tasks.TASK_MODULES, "toy", "train_toy")


def _equal(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


def test_the_readers_load_the_best_step_not_the_newest(best_run, toy_registered):
    workdir, best = best_run
    assert saved_steps(workdir) == [4, 8, 12] and saved_steps(workdir, "best") == [best]
    step, digest = checkpoint_identity(workdir, "best")
    assert step == best and checkpoint_identity(workdir)[0] == 12
    _, best_vars = restore_model(workdir, which="best")
    _, same_step = restore_model(workdir, step=best)  # the copy in checkpoints/ of that step
    _, newest = restore_model(workdir)
    assert _equal(best_vars, same_step) and not _equal(best_vars, newest)
    # tokenizing names its output folder after the checkpoint it read
    assert tokens_dir(str(workdir), which="best").endswith(checkpoint_id(best, digest))
    assert tokens_dir(str(workdir)) != tokens_dir(str(workdir), which="best")


def test_a_planner_config_reads_the_tokens_of_the_checkpoint_it_names(best_run):
    workdir, best = best_run
    config = ml_collections.ConfigDict({"task": "planner", "tokenizer_workdir": str(workdir),
                                        "tokenizer_checkpoint": "best"})
    with pytest.raises(ScemosError, match=f"no tokens for its best checkpoint .*step{best}-.*--checkpoint best"):
        open_tokens(config)


def test_best_asked_of_a_run_that_kept_none_is_a_one_line_error(tmp_path, toy_registered, monkeypatch):
    train_toy.skip_plots(monkeypatch)
    config = train_toy.toy_config(total_steps=2, checkpoint_every=2)  # eval_every absent: no validation
    train(config, tmp_path / "w", train_toy.make_task(config), progress=False)
    for read in (lambda: checkpoint_identity(tmp_path / "w", "best"),
                 lambda: restore_model(tmp_path / "w", which="best")):
        with pytest.raises(DataError, match=r"checkpoints_best: no best checkpoint .*eval_every") as info:
            read()
        assert "\n" not in str(info.value)
    with pytest.raises(ScemosError, match="checkpoint must be one of latest, best, got 'newest'"):
        restore_model(tmp_path / "w", which="newest")
    assert restore_model(tmp_path / "w")[1]  # the latest is still there


def test_generate_checkpoint_best_reaches_every_model(tmp_path, capsys):
    """`scemos generate --checkpoint best` reads checkpoints_best/ of the tokenizer, planner and
    refiner: a one-line error while none holds one, the models once each does."""
    import shutil

    import generate_workdir as gw

    from scemos_jax.cli import main
    from scemos_jax.generate import load_models

    w = gw.write_tiny_workdir(tmp_path / "W")
    argv = ["generate", "--workdir", str(w), "--checkpoint", "best", "--text", "walk", "--out", str(tmp_path / "o")]
    assert main(argv) == 2
    assert capsys.readouterr().err.strip().endswith(f"{w / 'tokenizer' / 'checkpoints_best'}: no best checkpoint "
                                                    "(a run keeps one only when it validates, eval_every > 0): use "
                                                    "the latest checkpoint, or train with --config.eval_every=N")
    # The newest state stands in as each model's best one, one model at a time: each is read from there.
    for name, missing_next in (("tokenizer", "planner"), ("planner", "refiner"), ("refiner", None)):
        shutil.copytree(w / name / "checkpoints", w / name / "checkpoints_best")
        if missing_next:
            with pytest.raises(DataError, match=f"{missing_next}/checkpoints_best: no best checkpoint"):
                load_models(w, which="best", text_encoder=gw.HashedTextEncoder())
    best = load_models(w, which="best", text_encoder=gw.HashedTextEncoder())
    latest = load_models(w, text_encoder=gw.HashedTextEncoder())
    assert _equal(best.planner_params, latest.planner_params) and _equal(best.tokenizer_vars, latest.tokenizer_vars)
    assert _equal(best.refiner_params, latest.refiner_params)
