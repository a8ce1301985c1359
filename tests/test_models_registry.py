"""Models and losses built from ml_collections config blocks."""

import ml_collections
import pytest

from scemos_jax.errors import ScemosError
from scemos_jax.models import registry
from scemos_jax.models.losses import tokenizer_loss


def test_builders_read_the_documented_keys():
    cfg = ml_collections.ConfigDict({"width": 64, "code_dim": 32, "codebook_size": 128, "causal": False,
                                     "norm": "group", "act": "relu",
                                     "scene": {"repr": "voxel", "fusion": "film", "grid": 16}})
    vq = registry.build_tokenizer(cfg)
    assert (vq.width, vq.code_dim, vq.codebook_size, vq.causal, vq.norm, vq.act) == (64, 32, 128, False, "group", "relu")
    assert (vq.scene_repr, vq.scene_fusion, vq.scene_grid) == ("voxel", "film", 16)
    pl = registry.build_planner({"num_layers": 3, "num_heads": 2, "width": 64, "bev_encoder": "cnn",
                                 "bev_cnn_widths": [8, 8, 8, 8, 8]})
    assert (pl.num_layers, pl.num_heads, pl.width, pl.bev_encoder, pl.bev_cnn_widths) == (3, 2, 64, "cnn", (8,) * 5)
    assert registry.build_refiner({"width": 48, "use_root_height": True}).use_root_height
    assert registry.build_evaluator({"embed_dim": 8}).embed_dim == 8
    assert registry.build_model("tokenizer", None).width == 512  # paper defaults


def test_unknown_keys_and_kinds_are_errors():
    with pytest.raises(ScemosError, match="widht"):
        registry.build_tokenizer({"widht": 3})
    with pytest.raises(ScemosError, match="rep"):
        registry.build_tokenizer({"scene": {"rep": "voxel"}})
    with pytest.raises(ScemosError, match="kind"):
        registry.build_model("gan", {})
    with pytest.raises(ScemosError, match="betta"):
        registry.build_loss("tokenizer", {"betta": 0.1})


def test_a_retired_key_says_what_replaced_it():
    # A workdir trained before the codebook upkeep changed: the message names the new key and the fix.
    with pytest.raises(ScemosError, match=r"dead_threshold .* replaced by model\.dead_fraction .* retrain"):
        registry.build_tokenizer({"width": 64, "dead_threshold": 1.0})


def test_build_loss_binds_weights():
    fn = registry.build_loss("tokenizer", ml_collections.ConfigDict({"beta": 0.25, "lambda_vel": 0.0}))
    assert fn.func is tokenizer_loss and fn.keywords == {"beta": 0.25, "lambda_vel": 0.0}


def test_build_model_from_a_whole_config_follows_its_scene_and_encoder_blocks():
    from scemos_jax.configs import load_config

    # A1 is the scene-agnostic tokenizer: its top-level scene block says so, not its model block.
    assert registry.build_model("tokenizer", load_config("tokenizer:a1")).scene_repr == "none"
    tiny = load_config("tokenizer:tiny")
    model = registry.build_model("tokenizer", tiny)
    assert (model.scene_repr, model.scene_grid) == (tiny.scene.repr, tiny.scene.grid)
    planner_cfg = load_config("planner:tiny")
    planner = registry.build_model("planner", planner_cfg)
    assert planner.bev_encoder == ("cnn" if planner_cfg.encoders.bev == "cnn" else "features")
    # The package exposes the builders and the modules.
    import scemos_jax.models as models

    assert isinstance(models.build_model("refiner", load_config("refiner:tiny")), models.TrajectoryRefiner)


def test_the_goal_head_follows_the_config_and_needs_the_overhead_view():
    from scemos_jax.configs import load_config

    with pytest.raises(ScemosError, match=r"oracle_goal was renamed model\.goal_input"):
        registry.build_planner({"width": 32, "num_heads": 2, "oracle_goal": True})
    cfg = load_config("planner:synthetic")
    planner = registry.build_model("planner", cfg)
    assert planner.predict_goal and planner.goal_input and planner.bev_extent == cfg.data.bev_extent
    cfg.data.bev_extent = 6.0
    assert registry.build_model("planner", cfg).bev_extent == 6.0  # the head's metres follow the view
    cfg.encoders.bev_view = "corner"  # a corner render is no map of the body frame
    with pytest.raises(ScemosError, match="overhead"):
        registry.build_model("planner", cfg)
