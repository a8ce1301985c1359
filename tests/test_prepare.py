"""The feature cache: keys follow their inputs, prepare is idempotent and resumable, and a missing
cache names the exact `scemos prepare` command."""

from __future__ import annotations

import json
import os
import shutil

import numpy as np
import pytest

from pipeline_fixtures import tiny_config, write_long_dataset
from scemos_jax import cli
from scemos_jax.features import cache, chunked
from scemos_jax.dataset import open_dataset
from scemos_jax.features import prepare as prep
from scemos_jax.features.prepare import prepare
from scemos_jax.errors import ScemosError


@pytest.fixture(scope="session")
def dataset(tmp_path_factory):
    return write_long_dataset(tmp_path_factory.mktemp("prepare") / "long")


def test_keys_change_with_their_inputs(dataset):
    base = tiny_config("tokenizer", dataset)
    key = {p: cache.part_key(base, p) for p in ("motion", "heightmap", "text")}
    fps = tiny_config("tokenizer", dataset, "--config.data.fps=15")
    assert cache.part_key(fps, "motion") != key["motion"]
    assert cache.part_key(fps, "heightmap") != key["heightmap"]  # built from the motion part
    grid = tiny_config("tokenizer", dataset, "--config.scene.grid=32")
    assert cache.part_key(grid, "motion") == key["motion"] and cache.part_key(grid, "heightmap") != key["heightmap"]
    text = tiny_config("planner", dataset, "--config.data.text_len=12")
    assert cache.part_key(text, "text") != cache.part_key(tiny_config("planner", dataset), "text")
    stride = tiny_config("planner", dataset)
    stride.data.bev_capture_stride = 5  # a key for the lead to add to experiments/common.py
    assert cache.part_inputs(stride, "bev")["capture_stride"] == 5
    assert cache.part_key(stride, "bev") != cache.part_key(tiny_config("planner", dataset), "bev")


def test_dataset_identity_follows_content(dataset, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(dataset, copy, ignore=shutil.ignore_patterns("cache"))
    assert cache.dataset_identity(str(copy)) == cache.dataset_identity(dataset)
    path = copy / "motions" / "sequences.json"
    records = json.loads(path.read_text())
    records[0]["annotations"][0]["text"] = "walk somewhere else"
    path.write_text(json.dumps(records))
    assert cache.dataset_identity(str(copy)) != cache.dataset_identity(dataset)


def test_missing_cache_names_the_prepare_command(dataset):
    config = tiny_config("tokenizer", dataset, "--config.data.fps=20")
    with pytest.raises(ScemosError) as err:
        cache.check_cache(config)
    message = str(err.value)
    assert "lacks motion" in message
    assert message.endswith(f"run: scemos prepare --config tokenizer:tiny "
                            f"--config.data.root={dataset} --config.data.fps=20")


def test_prepare_builds_once_then_is_a_no_op(dataset, capsys):
    argv = ["prepare", "--config", "experiments/evaluator.py:tiny", f"--config.data.root={dataset}",
            "--workers", "1", "--no-progress"]
    assert cli.main(argv) == 0
    first = capsys.readouterr().out
    assert "motion: built" in first and "text: built" in first
    config = tiny_config("evaluator", dataset)
    cache.check_cache(config)  # complete now
    text = cache.TextCache(cache.part_dir(config, "text"))
    assert text.features.shape[:2] == (len(text.texts), 8) and text.mask.shape == (len(text.texts), 8)
    assert "cross the room" in text.texts and text.mask.any(axis=1).all()
    motion = cache.MotionCache(cache.part_dir(config, "motion"))
    assert motion.features.shape[1] == 263 and np.isfinite(motion.stats.std).all()
    assert cli.main(argv) == 0
    second = capsys.readouterr().out
    assert "nothing to do" in second and "built" not in second


def test_prepare_resumes_from_finished_chunks(dataset, tmp_path):
    config = tiny_config("tokenizer", dataset)
    config.data.cache_dir = str(tmp_path / "cache")  # a fresh cache beside the shared dataset
    directory = cache.part_dir(config, "motion")
    os.makedirs(os.path.join(directory, "parts"))
    n = len(open_dataset(dataset))
    marker = prep.motion_chunk(str(config.data.root), 10.0, 0, n)
    marker["features"] = marker["features"] + 1000.0  # a recognisable pre-existing chunk
    chunked.atomic_save_npz(os.path.join(directory, "parts", "000000.npz"), marker)
    assert prepare(config, workers=1, progress=False, log=lambda _: None) == {"motion": "built"}
    motion = cache.MotionCache(directory)
    assert motion.features[0, 0] > 500.0  # the finished chunk was reused, not recomputed
    assert not os.path.exists(os.path.join(directory, "parts"))
