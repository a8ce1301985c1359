"""`scemos pipeline` orchestration: stage order, markers with config hashes, skipping, resume rules."""

from __future__ import annotations

import pytest

from pipeline_fixtures import write_long_dataset
from scemos_jax import configs
from scemos_jax.errors import ScemosError
from scemos_jax import workdir as layout
from scemos_jax.pipeline import markers, plan_stages, run_pipeline
from scemos_jax.model_configs import model_config

SPEC = "experiments/scemos.py:tiny"


def _config(root, *overrides):
    return configs.load_config(SPEC, [f"--config.data.root={root}", *overrides])


@pytest.fixture(scope="session")
def prepared(tmp_path_factory):
    """A tiny pipeline workdir whose `prepare` stage ran (the cache is real)."""
    base = tmp_path_factory.mktemp("stages")
    root = write_long_dataset(base / "data")
    w = base / "W"
    lines = []
    result = run_pipeline(_config(root), w, only=["prepare"], progress=False, log=lines.append)
    return root, w, result, lines


def test_stage_order_and_blocks(tmp_path):
    config = configs.load_config("experiments/scemos.py:demo", ["--config.data.root=/data"])
    assert config.baselines.a1 and config.planner.model.codebook_size == config.tokenizer.model.codebook_size
    pl = model_config(config, "planner", tmp_path)
    assert pl.data.root == "/data" and pl.encoders.text_dim == 384
    assert pl.tokenizer_workdir == str((tmp_path / "tokenizer").resolve())
    a1_pl = model_config(config, "planner", tmp_path, "a1_tokenizer", layout.baseline_dir(tmp_path) / "tokenizer")
    assert a1_pl.tokenizer_workdir.endswith("baselines/a1/tokenizer")


def test_prepare_ran_and_wrote_stats(prepared):
    _, w, result, lines = prepared
    assert result == [("prepare", "ran")]
    assert (w / layout.STATS).is_file() and markers.read_marker(w, "prepare")["outputs"]["stats"]
    assert any(line.startswith("stage prepare: run") for line in lines)


def test_rerun_skips_done_stage(prepared):
    root, w, _, _ = prepared
    lines = []
    assert run_pipeline(_config(root), w, only=["prepare"], progress=False, log=lines.append) == [("prepare", "skipped")]
    assert any("stage prepare: skip" in line for line in lines)


def test_plan_shows_what_runs(prepared):
    root, w, _, _ = prepared
    plan = plan_stages(_config(root), w)
    assert [n for n, _, _ in plan] == ["prepare", "tokenizer", "tokenize", "planner", "refiner", "evaluator", "evaluate"]
    assert [s for _, _, s in plan] == ["done"] + ["run"] * 6


def test_hashes_follow_dependencies(prepared):
    root, w, _, _ = prepared
    base = {n: h for n, h, _ in plan_stages(_config(root), w)}
    changed = {n: h for n, h, _ in plan_stages(_config(root, "--config.tokenizer.total_steps=7"), w)}
    assert changed["prepare"] == base["prepare"] and changed["evaluator"] == base["evaluator"]
    for name in ("tokenizer", "tokenize", "planner", "refiner", "evaluate"):
        assert changed[name] != base[name]


def test_a_key_added_later_leaves_older_hashes_until_it_is_set(prepared):
    # model.loss.goal_augment came after runs were made: at "none" (training as before) a config
    # without the key hashes the same; set, it reruns the planner and what reads it
    root, w, _, _ = prepared
    base = {n: h for n, h, _ in plan_stages(_config(root), w)}
    older = _config(root)
    with older.unlocked():
        del older.planner.model.loss["goal_augment"]
    assert {n: h for n, h, _ in plan_stages(older, w)} == base
    turned = {n: h for n, h, _ in plan_stages(_config(root, "--config.planner.model.loss.goal_augment=mirror"), w)}
    assert [n for n in base if turned[n] != base[n]] == ["planner", "evaluate"]
    # so did generate.candidates: at 1 the evaluation's hash is as before, at 4 only it reruns
    with older.unlocked():
        del older.generate["candidates"]
    assert {n: h for n, h, _ in plan_stages(older, w)} == base
    many = {n: h for n, h, _ in plan_stages(_config(root, "--config.generate.candidates=4"), w)}
    assert [n for n in base if many[n] != base[n]] == ["evaluate"]


def test_a_stage_needs_its_upstream(prepared):
    root, w, _, _ = prepared
    with pytest.raises(ScemosError, match="needs tokenize first"):
        run_pipeline(_config(root), w, only=["planner"], progress=False, log=lambda _: None)
    with pytest.raises(ScemosError, match="unknown stage"):
        run_pipeline(_config(root), w, only=["nope"], progress=False, log=lambda _: None)


def test_changed_inputs_of_a_trained_stage_are_refused(prepared, tmp_path):
    root, w, _, _ = prepared
    (w / layout.TOKENIZER).mkdir(exist_ok=True)
    markers.write_marker(w, "tokenizer", "0123456789abcdef", 1.0, {})  # a run with other inputs
    try:
        with pytest.raises(ScemosError, match="inputs changed"):
            run_pipeline(_config(root), w, only=["tokenizer"], progress=False, log=lambda _: None)
    finally:
        layout.marker_path(w, "tokenizer").unlink()
        (w / layout.TOKENIZER).rmdir()
