"""The tokenizer's task was called "vqvae" before it was renamed "tokenizer": workdirs and exported
weights written then keep loading (configs.config_from_dict spells the old name today's way), and
the old shipped config names are refused in one line that names the new one."""

from __future__ import annotations

import hashlib
import json
import pathlib
import sys

import jax
import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import generate_workdir as gw  # noqa: E402

from scemos_jax import cli, configs, model_configs  # noqa: E402
from scemos_jax.generate import load_exported  # noqa: E402
from scemos_jax.generate.weights import Export  # noqa: E402
from scemos_jax.train.checkpoint import restore_model  # noqa: E402
from scemos_jax.train.loop import check_workdir_config  # noqa: E402


def _spell_tasks_old(value):
    """A config dict as the code before the rename wrote it: every task "tokenizer" -> "vqvae"."""
    if not isinstance(value, dict):
        return value
    return {k: "vqvae" if k == "task" and v == "tokenizer" else _spell_tasks_old(v) for k, v in value.items()}


def _rewrite_json(path: pathlib.Path) -> None:
    path.write_text(json.dumps(_spell_tasks_old(json.loads(path.read_text())), indent=2, sort_keys=True) + "\n")


@pytest.fixture(scope="module")
def old_workdir(tmp_path_factory, tiny_dataset):
    """A pipeline workdir whose config files say "vqvae", as made before the rename, and the
    tokenizer's variables restored before its config.json was rewritten."""
    w = gw.write_tiny_workdir(tmp_path_factory.mktemp("renamed") / "W", data_root=tiny_dataset)
    evaluator = configs.load_config("experiments/evaluator.py:tiny", [f"--config.encoders.text_dim={gw.TEXT_DIM}",
                                                                      f"--config.data.root={tiny_dataset}"])
    gw.write_train_workdir(evaluator, w / "evaluator", seed=7)
    configs.save_config(configs.load_config("experiments/scemos.py:tiny", [f"--config.data.root={tiny_dataset}"]), w)
    _, before = restore_model(w / "tokenizer", expected_task="tokenizer")
    for path in (w / "tokenizer" / "config.json", w / "config.json"):
        _rewrite_json(path)
    assert json.loads((w / "tokenizer" / "config.json").read_text())["task"] == "vqvae"
    return w, before


def test_a_tokenizer_saved_as_vqvae_restores_and_resumes(old_workdir, tiny_dataset, capsys):
    w, before = old_workdir
    config, variables = restore_model(w / "tokenizer", expected_task="tokenizer")
    assert config.task == "tokenizer"
    assert jax.tree.all(jax.tree.map(np.array_equal, variables, before))
    # `scemos train --config tokenizer:tiny` in that workdir continues it: the configs agree
    check_workdir_config(w / "tokenizer", gw.tiny_configs(tiny_dataset)["tokenizer"], force=False)
    assert "vqvae" not in capsys.readouterr().err  # no warning about the old name


def test_a_pipeline_config_saved_with_vqvae_reads_with_todays_names(old_workdir):
    w, _ = old_workdir
    assert json.loads((w / "config.json").read_text())["baselines"]["a1_tokenizer"]["task"] == "vqvae"
    config = configs.config_from_workdir(w)
    assert config.tokenizer.task == config.baselines.a1_tokenizer.task == "tokenizer"
    model_configs.check_pipeline_config(config)  # which checks every block's task


def _old_export(folder: pathlib.Path) -> None:
    """Rewrite an export as the code before the rename wrote it, its manifest's digests to match."""
    manifest = json.loads((folder / "weights.json").read_text())
    for rel in ("tokenizer.json", "pipeline.json"):
        _rewrite_json(folder / rel)
        data = (folder / rel).read_bytes()
        manifest["files"][rel] = {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    manifest["total_bytes"] = sum(e["bytes"] for e in manifest["files"].values())
    (folder / "weights.json").write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")


def test_an_export_made_before_the_rename_reads_back(old_workdir, tmp_path):
    w, before = old_workdir
    out = tmp_path / "weights"
    assert cli.main(["export-weights", "--workdir", str(w), "--out", str(out), "--dtype", "float32"]) == 0
    assert json.loads((out / "tokenizer.json").read_text())["task"] == "tokenizer"  # what exports write now
    _old_export(out)
    assert json.loads((out / "tokenizer.json").read_text())["config"]["task"] == "vqvae"
    export = Export(out)
    info, config, variables = export.model("tokenizer")
    assert info["task"] == "vqvae" and config.task == "tokenizer"
    assert jax.tree.all(jax.tree.map(np.array_equal, variables, jax.device_get(before)))
    assert export.pipeline_config().tokenizer.task == "tokenizer"
    models = load_exported(out, text_encoder=gw.HashedTextEncoder())
    assert int(models.tokenizer.codebook_size) == int(config.model.codebook_size)


@pytest.mark.parametrize("spec, new", [("vqvae:tiny", "use tokenizer "),
                                       ("experiments/vqvae.py:tiny", "use experiments/tokenizer.py ")])
def test_the_old_config_names_are_refused_naming_the_new(spec, new, tmp_path, capsys):
    assert cli.main(["train", "--config", spec, "--workdir", str(tmp_path / "w")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "was renamed" in err and new in err
    assert not (tmp_path / "w").exists()
