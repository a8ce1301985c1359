"""Fine-tuning (train/finetune.py): a run started from saved variables trains only the modules
`train_only` names; the other parameters and the non-parameter collections stay bit for bit."""

from __future__ import annotations

import pathlib
import sys

import numpy as np
import pytest
from flax import traverse_util

from scemos_jax.errors import DataError, ScemosError
from scemos_jax.train.checkpoint import restore_model
from scemos_jax.train.loop import train
from scemos_jax.train.state import host_copy
from scemos_jax.train.variables_io import encode_variables

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import train_toy  # noqa: E402


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """The variables of a 10-step toy run, as a float32 safetensors file."""
    root = tmp_path_factory.mktemp("finetune")
    config = train_toy.toy_config(total_steps=10, checkpoint_every=10)
    state = host_copy(train(config, root / "base", train_toy.make_task(config), progress=False))
    path = root / "toy.safetensors"
    path.write_bytes(encode_variables(state.variables, "float32"))
    return path, traverse_util.flatten_dict(state.variables, sep="/")


def _finetune(workdir, path, only):
    config = train_toy.toy_config(total_steps=5, checkpoint_every=5, init_from=str(path), train_only=only)
    return traverse_util.flatten_dict(host_copy(train(config, workdir, train_toy.make_task(config),
                                                      progress=False)).variables, sep="/")


def test_only_the_named_module_trains_and_the_rest_stays_as_loaded(saved, tmp_path, monkeypatch):
    path, before = saved
    after = _finetune(tmp_path / "ft", path, "Dense_1")
    monkeypatch.setattr("scemos_jax.train.tasks.get_task", train_toy.make_task)  # the toy is no shipped task
    _, restored = restore_model(tmp_path / "ft")  # its checkpoint reads back with the restricted optimiser
    np.testing.assert_equal(traverse_util.flatten_dict(restored, sep="/"), after)
    assert set(after) == set(before)
    for key in before:
        if key.startswith("params/Dense_1/"):
            assert not np.array_equal(after[key], before[key]), key
        else:  # Dense_0 and the "stats" collection (updated by the loss in a normal run)
            np.testing.assert_array_equal(after[key], before[key], err_msg=key)


def test_without_train_only_every_variable_moves_from_the_loaded_start(saved, tmp_path):
    path, before = saved
    after = _finetune(tmp_path / "all", path, "")
    assert all(not np.array_equal(after[k], before[k]) for k in before)


def test_a_file_of_another_model_or_an_unknown_module_is_refused_by_name(saved, tmp_path):
    path, before = saved
    other = {k: v for k, v in before.items() if k != "params/Dense_1/bias"}
    bad = tmp_path / "other.safetensors"
    bad.write_bytes(encode_variables(traverse_util.unflatten_dict(other, sep="/"), "float32"))
    with pytest.raises(DataError, match="other.safetensors: has no params/Dense_1/bias"):
        _finetune(tmp_path / "a", bad, "")
    with pytest.raises(ScemosError, match="train_only names decoder"):
        _finetune(tmp_path / "b", path, "decoder")
    with pytest.raises(DataError, match="no such file"):
        _finetune(tmp_path / "c", tmp_path / "missing.safetensors", "")
