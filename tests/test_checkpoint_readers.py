"""The readers' side of train/checkpoint.py (generation, evaluation, tokenizing): the digest is
checked, a damaged newest checkpoint is named and skipped (or refused when that exact one is
asked for), and reading writes nothing and logs no notices."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest

from generate_workdir import tiny_configs, write_train_workdir
from scemos_jax.errors import DataError
from scemos_jax.train.checkpoint import checkpoint_identity, restore_model


@pytest.fixture(scope="module")
def refiner_workdir(tmp_path_factory):
    """A refiner train workdir with checkpoints at steps 0 and 3 (different parameters)."""
    workdir = tmp_path_factory.mktemp("ckpt") / "refiner"
    states = write_train_workdir(tiny_configs()["refiner"], workdir, seed=0, steps=(0, 3))
    return workdir, states


def _tree(path):
    return sorted((str(p.relative_to(path)), p.stat().st_size, p.stat().st_mtime_ns) for p in path.rglob("*"))


def _first_leaf(variables):
    import jax

    return np.asarray(jax.tree.leaves(variables["params"])[0])


def _meta(workdir, step):
    return workdir / "checkpoints" / str(step) / "meta" / "metadata"


def test_restore_model_reads_the_newest_and_writes_nothing(refiner_workdir, caplog):
    workdir, states = refiner_workdir
    before = _tree(workdir)
    with caplog.at_level(logging.WARNING):  # what a user sees on the terminal
        config, variables = restore_model(workdir, expected_task="refiner")
        _, older = restore_model(workdir, step=0)
    assert [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING] == []
    assert _tree(workdir) == before  # read-only: no folder, lock or checkpoint touched
    assert config.task == "refiner"
    np.testing.assert_array_equal(_first_leaf(variables), _first_leaf({"params": states[1].params}))
    np.testing.assert_array_equal(_first_leaf(older), _first_leaf({"params": states[0].params}))
    step, digest = checkpoint_identity(workdir)
    assert step == 3 and digest == json.loads(_meta(workdir, 3).read_text())["digest"]


def test_a_wrong_digest_is_refused_or_skipped(refiner_workdir, tmp_path, capfd):
    import shutil

    workdir = tmp_path / "refiner"
    shutil.copytree(refiner_workdir[0], workdir)
    meta = json.loads(_meta(workdir, 3).read_text())
    meta["digest"] = "0" * 64  # the state no longer matches what was saved
    _meta(workdir, 3).write_text(json.dumps(meta))
    with pytest.raises(DataError, match="step 3: ValueError: state digest mismatch"):
        restore_model(workdir, step=3)  # what tokenizing asks for: exactly this checkpoint
    _, variables = restore_model(workdir)  # generation and evaluation: the previous one, named
    assert "using step 0; newer checkpoints unreadable (step 3" in capfd.readouterr().err
    np.testing.assert_array_equal(_first_leaf(variables), _first_leaf({"params": refiner_workdir[1][0].params}))


def test_reader_errors_name_the_folder(refiner_workdir, tmp_path):
    workdir = refiner_workdir[0]
    with pytest.raises(DataError, match="config.task is 'refiner', expected 'planner'"):
        restore_model(workdir, expected_task="planner")
    with pytest.raises(DataError, match=r"no checkpoint at step 7 \(steps \[0, 3\]\)"):
        restore_model(workdir, step=7)
    (tmp_path / "config.json").write_text((workdir / "config.json").read_text())
    with pytest.raises(DataError, match=f"{tmp_path}/checkpoints: no checkpoints"):
        checkpoint_identity(tmp_path)
    with pytest.raises(DataError, match="config.json: missing"):
        restore_model(tmp_path / "nowhere")
