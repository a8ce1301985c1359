"""`checkpoint = "best"` in a pipeline config: tokenize, the planner and refiner's tokens and the
evaluation read each model's best checkpoint by validation loss; "latest" keeps the stage hashes a
run made before the key had, so its finished stages stay done."""

from __future__ import annotations

import json
import os
import pathlib
import sys

import jax
import numpy as np
import pytest

from pipeline_fixtures import write_long_dataset
from scemos_jax import configs
from scemos_jax.cli import main
from scemos_jax.features import cache
from scemos_jax.features.token_store import checkpoint_id
from scemos_jax.train.tokens import open_tokens, tokens_dir
from scemos_jax.errors import ScemosError
from scemos_jax.pipeline import markers, run_pipeline
from scemos_jax.model_configs import model_config
from scemos_jax.pipeline.stages import build_stages, stage_hashes
from scemos_jax.train.checkpoint import checkpoint_identity, restore_model

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import generate_workdir as gw  # noqa: E402

SYNTHETIC = "experiments/scemos.py:synthetic"
# The stage hashes of `experiments/scemos.py:synthetic` (data root /scemos-pin/data whose identity
# is "pinned-dataset", workdir /scemos-pin/w) as commit 0f9df52 computed them, before the
# `checkpoint` key existed: the stages that a run of that config may have finished must keep them,
# or a resumed run would train them again. The planner's hashes (and evaluate's, which reads the
# planner) moved when experiments/planner.py gained `tokenizer_checkpoint`, before any planner ran.
PINNED = {"prepare": "8b7fb6d49a127395", "tokenizer": "b9eabce8c6727ad3", "tokenize": "5a86a0a24341c31b",
          "refiner": "041864629a57481f", "evaluator": "99052b3a35a4df06", "a1_tokenizer": "e96c2855319ed329",
          "a1_tokenize": "6794ab2e4d8f53d9", "a1_refiner": "4927090a5bbf1965"}
VALIDATE = ("--config.tokenizer.eval_every=500", "--config.planner.eval_every=500",
            "--config.refiner.eval_every=500", "--config.baselines.a1_tokenizer.eval_every=500")


def _synthetic_hashes(monkeypatch, *overrides) -> dict:
    monkeypatch.setattr(cache, "dataset_identity", lambda root: "pinned-dataset")
    config = configs.load_config(SYNTHETIC, ["--config.data.root=/scemos-pin/data", *overrides])
    return stage_hashes(build_stages(config, "/scemos-pin/w"))


def test_latest_keeps_the_hashes_of_the_finished_stages(monkeypatch):
    latest = _synthetic_hashes(monkeypatch)
    assert {k: latest[k] for k in PINNED} == PINNED
    assert latest == _synthetic_hashes(monkeypatch, "--config.checkpoint=latest")
    validated = _synthetic_hashes(monkeypatch, *VALIDATE)
    best = _synthetic_hashes(monkeypatch, "--config.checkpoint=best", *VALIDATE)
    readers = ("tokenize", "planner", "refiner", "a1_tokenize", "a1_planner", "a1_refiner", "evaluate")
    assert all(best[k] != validated[k] for k in readers)  # best changes what reads a checkpoint, and only that
    assert {k: best[k] for k in best if k not in readers} == {k: validated[k] for k in best if k not in readers}


def test_checkpoint_choice_errors_name_the_field(tmp_path):
    def build(*overrides):
        config = configs.load_config("experiments/scemos.py:tiny", ["--config.data.root=/data", *overrides])
        build_stages(config, tmp_path)

    with pytest.raises(ScemosError, match=r"config.checkpoint must be one of latest, best, got 'newest'"):
        build("--config.checkpoint=newest")
    with pytest.raises(ScemosError, match=r"config.tokenizer.eval_every=0 keeps none; set "
                                          r"--config.tokenizer.eval_every=N"):
        build("--config.checkpoint=best")
    with pytest.raises(ScemosError, match=r"config.planner.tokenizer_checkpoint='best' differs from "
                                          r"config.checkpoint='latest'"):
        build("--config.planner.tokenizer_checkpoint=best")


def test_a_planner_config_takes_tokenizer_checkpoint_on_the_command_line():
    config = configs.load_config("experiments/planner.py:tiny", ["--config.tokenizer_checkpoint=best"])
    assert config.tokenizer_checkpoint == "best"
    # The refiner's file has no such key: adding it would change the refiner stage's hash (above).
    with pytest.raises(ScemosError, match="unknown config key 'tokenizer_checkpoint'"):
        configs.load_config("experiments/refiner.py:tiny", ["--config.tokenizer_checkpoint=best"])


def _equal(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


@pytest.fixture(scope="module")
def best_run(tmp_path_factory):
    """A tiny pipeline with checkpoint = "best" whose models stand in for trained ones: random
    variables at steps 0 and 1, step 0 kept as the best (so best != newest); prepare, tokenize and
    evaluate run for real, except that the text is encoded by a hashed featuriser and each case's
    "generated" motion is its ground truth (these tests check which checkpoints are read, and
    compiling generation would take most of a minute here)."""
    base = tmp_path_factory.mktemp("best_pipeline")
    root = write_long_dataset(base / "data")
    config = configs.load_config("experiments/scemos.py:tiny", [
        f"--config.data.root={root}", "--config.checkpoint=best", "--config.tokenizer.eval_every=2",
        "--config.planner.eval_every=2", "--config.refiner.eval_every=2", "--config.evaluate.max_cases=2",
        "--config.evaluate.max_frames=16", "--config.evaluate.shuffled_bev=false",
        "--config.evaluate.without_refiner=false", "--config.evaluate.voxel=0.1"])
    w = base / "W"
    run_pipeline(config, w, only=["prepare"], progress=False, workers=1, log=lambda _: None)
    hashes = stage_hashes(build_stages(config, w))
    for seed, name in enumerate(("tokenizer", "planner", "refiner", "evaluator")):
        best = None if name == "evaluator" else 0  # the evaluator validates nothing: read at its newest
        gw.write_train_workdir(model_config(config, name, w), w / name, seed=seed, steps=(0, 1), best=best)
        markers.write_marker(w, name, hashes[name], 0.0, {"workdir": str(w / name)})
    import scemos_jax.generate as gen
    from scemos_jax.evaluate import runner

    real, loaded = gen.load_models, []

    def load_models(workdir, **kw):
        loaded.append((kw.get("which"), real(workdir, text_encoder=gw.HashedTextEncoder(), **kw)))
        return loaded[-1][1]

    mp = pytest.MonkeyPatch()
    mp.setattr(gen, "load_models", load_models)
    def ground_truth_cases(models, ds, cases, *a, **k):  # generate_cases' contract, without a model's cost
        out = runner.ground_truth_motions(ds, cases, 10.0)
        for twin in ("other_root", "unprojected"):  # the lists it fills with the same motions' other versions
            if k.get(twin) is not None:
                k[twin] += out
        return out

    mp.setattr(runner, "generate_cases", ground_truth_cases)
    try:
        ran = run_pipeline(config, w, only=["tokenize", "evaluate"], progress=False, log=lambda _: None)
    finally:
        mp.undo()
    assert ran == [("tokenize", "ran"), ("evaluate", "ran")]
    return config, w, loaded


def test_tokenize_encodes_the_best_checkpoint(best_run):
    _, w, _ = best_run
    tok = str(w / "tokenizer")
    best = tokens_dir(tok, which="best")
    assert best.endswith(checkpoint_id(*checkpoint_identity(tok, "best"))) and "/step0-" in best
    assert markers.read_marker(w, "tokenize")["outputs"]["tokens"] == best
    assert not os.path.exists(tokens_dir(tok))  # the newest (step 1) was not encoded


def test_planner_and_refiner_read_the_best_tokens(best_run):
    config, w, _ = best_run
    for name in ("planner", "refiner"):
        cfg = model_config(config, name, w)
        assert cfg.tokenizer_checkpoint == "best"
        assert open_tokens(cfg).directory == tokens_dir(str(w / "tokenizer"), which="best")


def test_evaluate_loads_and_records_the_best_checkpoints(best_run):
    _, w, loaded = best_run
    assert [which for which, _ in loaded] == ["best"]  # W's models (no A1 here), read once
    models = loaded[0][1]
    _, best = restore_model(w / "planner", which="best")
    _, newest = restore_model(w / "planner")
    assert _equal(models.planner_params, best["params"]) and not _equal(models.planner_params, newest["params"])
    report = json.loads((w / "report.json").read_text())
    ids = {n: checkpoint_id(*checkpoint_identity(w / n, "best")) for n in ("tokenizer", "planner", "refiner")}
    assert report["checkpoints"] == {"which": "best", **ids,
                                     "evaluator": checkpoint_id(*checkpoint_identity(w / "evaluator"))}
    assert all(v.startswith("step0-") for v in ids.values()) and report["checkpoints"]["evaluator"].startswith("step1-")
    assert "teacher-forced GT tokens" in report["table1"]  # read the best checkpoint's tokens
    assert report["table2"]["SceMoS tokenizer (height map)"]["windows"] > 0
    assert "Checkpoints (best): tokenizer `step0-" in (w / "report.md").read_text()


def test_scemos_evaluate_takes_the_workdir_choice_unless_told(best_run, tmp_path, monkeypatch):
    _, w, _ = best_run
    from scemos_jax.evaluate import runner

    seen = []
    monkeypatch.setattr(runner, "evaluate_workdir",
                        lambda *a, which, **k: seen.append(which) or {"manifest": {"num_cases": 0}})
    out = str(tmp_path / "r.json")
    assert main(["evaluate", "--workdir", str(w), "--out", out]) == 0
    assert main(["evaluate", "--workdir", str(w), "--out", out, "--checkpoint", "latest"]) == 0
    assert seen == ["best", "latest"]  # W/config.json says best; the flag overrides it
