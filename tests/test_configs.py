"""Config loading, variants, typed overrides, unknown-key errors and the saved config."""

from __future__ import annotations

import pathlib

import pytest

from scemos_jax.configs import (apply_overrides, config_differences, config_from_workdir, load_config,
                                save_config)
from scemos_jax.errors import ScemosError

EXP = pathlib.Path(__file__).resolve().parents[1] / "experiments"
VARIANTS = {
    "tokenizer": ("paper", "released", "synthetic", "tiny", "a1", "a2_16", "a2_64", "a3_voxel", "a4_film",
                  "a4_xattn", "noncausal"),
    "planner": ("paper", "released", "synthetic", "tiny"),
    "refiner": ("paper", "released", "synthetic", "tiny"),
    "evaluator": ("paper", "released", "synthetic", "tiny"),
}
COMMON_KEYS = ("seed", "total_steps", "batch_size", "log_every", "checkpoint_every", "keep_checkpoints",
               "optimizer.name", "optimizer.lr", "optimizer.weight_decay", "optimizer.warmup_steps",
               "optimizer.decay", "optimizer.clip_norm", "optimizer.b1", "optimizer.b2", "data.root",
               "data.fps", "data.window", "data.tokens_per_window", "data.frames_per_token",
               "data.bev_stride", "data.num_workers", "scene.repr", "scene.fusion", "scene.grid",
               "scene.radius", "scene.ceiling_cut")


def _get(c, dotted):
    for part in dotted.split("."):
        c = c[part]
    return c


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_every_variant_loads_with_the_common_keys(name):
    for variant in VARIANTS[name]:
        c = load_config(f"{EXP}/{name}.py:{variant}")
        assert c.task == name and c.variant == variant
        for key in COMMON_KEYS:
            _get(c, key)  # raises KeyError when missing
    assert load_config(f"{EXP}/{name}.py").variant == "paper"  # the default


def test_paper_tokenizer_has_the_published_hyper_parameters():
    c = load_config(f"{EXP}/tokenizer.py")
    assert (c.optimizer.name, c.optimizer.lr, c.batch_size) == ("adam", 1e-5, 128)
    m = c.model
    assert (m.width, m.codebook_size, m.code_dim, m.down_t, m.depth, m.dilation_growth) == (512, 1024, 512, 2, 3, 3)
    assert m.loss.beta == 0.1 and m.loss.lambda_rec == 1.0 and m.causal
    assert (c.data.window, c.data.tokens_per_window, c.data.fps) == (80, 20, 10)
    assert (c.scene.grid, c.scene.radius, c.scene.repr, c.scene.fusion) == (32, 0.6, "heightmap", "concat")
    p = load_config(f"{EXP}/planner.py")
    assert (p.model.num_layers, p.model.num_heads, p.model.width, p.batch_size) == (8, 8, 512, 32)
    r = load_config(f"{EXP}/planner.py:released")
    assert (r.model.num_layers, r.optimizer.name, r.optimizer.lr, r.model.loss.p_drop_text) == (12, "adamw", 7e-5, 0.0)


def test_ablations_change_only_their_own_keys():
    paper = load_config(f"{EXP}/tokenizer.py")
    expect = {"a1": ["scene.repr", "variant"], "a2_16": ["scene.grid", "variant"],
              "a2_64": ["scene.grid", "variant"], "a3_voxel": ["scene.grid", "scene.repr", "variant"],
              "a4_film": ["scene.fusion", "variant"], "a4_xattn": ["scene.fusion", "variant"],
              "noncausal": ["model.causal", "variant"]}
    for variant, keys in expect.items():
        assert config_differences(paper, load_config(f"{EXP}/tokenizer.py:{variant}")) == keys


def test_overrides_are_parsed_to_the_field_type():
    c = load_config(f"{EXP}/tokenizer.py:tiny", [
        "--config.optimizer.lr=1e-4", "--config.total_steps=1e3", "--config.model.causal=false",
        "--config.data.root=/data/x", "--config.model.scene.voxel_widths=(8, 16)", "--config.seed=7"])
    assert c.optimizer.lr == 1e-4 and isinstance(c.optimizer.lr, float)
    assert c.total_steps == 1000 and isinstance(c.total_steps, int)
    assert c.model.causal is False
    assert c.data.root == "/data/x"
    assert tuple(c.model.scene.voxel_widths) == (8, 16)
    assert c.seed == 7


@pytest.mark.parametrize("override, message", [
    ("--config.optimizer.lrr=1", "unknown config key 'optimizer.lrr'"),
    ("--config.nope.lr=1", "unknown config key 'nope'"),
    ("--config.total_steps=ten", "expected an int"),
    ("--config.model.causal=maybe", "expected a bool"),
    ("--config.optimizer=3", "names a group"),
    ("--config.seed", "needs a value"),
])
def test_bad_overrides_are_clear_errors(override, message):
    with pytest.raises(ScemosError, match=message):
        load_config(f"{EXP}/tokenizer.py:tiny", [override])


def test_bad_specs_are_clear_errors(tmp_path):
    with pytest.raises(ScemosError, match="unknown variant"):
        load_config(f"{EXP}/tokenizer.py:nonsense")
    with pytest.raises(ScemosError, match="not found"):
        load_config(f"{tmp_path}/missing.py")
    (tmp_path / "broken.py").write_text("raise RuntimeError('boom')\n")
    with pytest.raises(ScemosError, match="boom"):
        load_config(f"{tmp_path}/broken.py")


def test_saved_config_round_trips_through_the_workdir(tmp_path):
    c = load_config(f"{EXP}/planner.py:tiny", ["--config.optimizer.lr=0.5"])
    save_config(c, tmp_path)
    back = config_from_workdir(tmp_path)
    assert config_differences(c, back) == []
    assert back.optimizer.lr == 0.5
    apply_overrides(back, ["optimizer.lr=0.25"])
    assert config_differences(c, back) == ["optimizer.lr"]
    with pytest.raises(ScemosError, match="not a training workdir"):
        config_from_workdir(tmp_path / "empty")


def test_a_pipeline_config_saved_before_a_key_existed_reads_with_its_old_value(tmp_path):
    import json

    c = load_config(f"{EXP}/scemos.py:tiny")
    old = json.loads(json.dumps(c.to_dict(), default=list))
    del old["generate"]["candidates"], old["evaluate"]["one_candidate"]
    (tmp_path / "config.json").write_text(json.dumps(old))
    back = config_from_workdir(tmp_path)
    assert back.generate.candidates == 1 and back.evaluate.one_candidate is True
    assert config_differences(c, back) == []
    apply_overrides(back, ["generate.candidates=4"])  # the override an old release needs
    assert back.generate.candidates == 4


def test_command_line_overrides_take_the_config_flag_syntax():
    from scemos_jax.cli import split_overrides

    rest, overrides = split_overrides(["train", "--config", "tokenizer:tiny", "--config.seed", "7",
                                       "--config.model.causal", "--noconfig.plot_every_checkpoint",
                                       "--config.optimizer.lr=1e-4", "--config.optimizer.warmup_steps", "-1",
                                       "--workdir", "W"])
    assert rest == ["train", "--config", "tokenizer:tiny", "--workdir", "W"]
    assert overrides == ["seed=7", "model.causal", "plot_every_checkpoint=false", "optimizer.lr=1e-4",
                         "optimizer.warmup_steps=-1"]
    c = load_config(f"{EXP}/tokenizer.py:tiny", [o for o in overrides if "warmup" not in o])
    assert c.seed == 7 and c.model.causal is True and c.plot_every_checkpoint is False


def test_a_command_without_a_config_refuses_overrides(tmp_path, capsys):
    from scemos_jax.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(["synth", "--out", str(tmp_path / "d"), "--scenes", "1", "--config.foo=1"])
    assert exit_info.value.code == 2 and "takes no config" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


def test_help_with_a_config_lists_its_keys(capsys):
    from scemos_jax.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--config", "tokenizer:tiny", "--help"])
    out = capsys.readouterr().out
    assert exit_info.value.code == 0 and "config keys of tokenizer:tiny" in out
    assert "  optimizer.lr = " in out and "  scene.grid = " in out
