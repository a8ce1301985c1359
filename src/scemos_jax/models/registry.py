"""Build the models and their loss functions from ml_collections config blocks.

`build_model(kind, config)` builds a model from a whole experiment config (or a bare model
block). Each builder reads one model block (e.g. `config.model`); missing keys take the model's field defaults
(docs/models.md lists them and says where each comes from: the paper, or the released code where it is silent),
unknown keys raise ScemosError (a typo must not silently fall back to a default). The keys are the
tables in docs/models.md. `build_loss(kind, loss_cfg)` binds a `loss` block's weights.
"""

from __future__ import annotations

import functools
from typing import Any, Callable, Mapping

from scemos_jax.errors import ScemosError
from scemos_jax.models import losses
from scemos_jax.models.evaluator import MotionEvaluator
from scemos_jax.models.planner import MotionPlanner
from scemos_jax.models.refiner import TrajectoryRefiner
from scemos_jax.models.tokenizer import MotionVQVAE

_IGNORED = {"name", "loss"}  # a model block may carry its loss weights and a name beside the fields

TOKENIZER_KEYS = {"width": "width", "code_dim": "code_dim", "codebook_size": "codebook_size",
              "down_t": "down_t", "depth": "depth", "dilation_growth": "dilation_growth", "norm": "norm",
              "act": "act", "causal": "causal", "encoder_causal": "encoder_causal",
              "ema_decay": "ema_decay", "dead_fraction": "dead_fraction", "input_dim": "input_dim"}
SCENE_KEYS = {"repr": "scene_repr", "fusion": "scene_fusion", "grid": "scene_grid",
              "proj_dim": "scene_proj_dim", "cell_dim": "scene_cell_dim", "cell_patch": "scene_cell_patch",
              "voxel_widths": "scene_voxel_widths", "fusion_heads": "fusion_heads"}
PLANNER_KEYS = {k: k for k in ("codebook_size", "width", "num_layers", "num_heads", "mlp_ratio", "dropout",
                               "max_len", "num_bev_tokens", "bev_encoder", "bev_cnn_widths", "bev_cnn_dim",
                               "goal_input", "predict_goal", "bev_extent", "goal_grid", "goal_widths")}
REFINER_KEYS = {k: k for k in ("width", "num_stacks", "depth", "dilation_growth", "norm", "act", "causal",
                               "use_root_height")}
EVALUATOR_KEYS = {k: k for k in ("input_dim", "width", "num_layers", "num_heads", "embed_dim", "dropout",
                                 "temperature", "learn_temperature")}
LOSS_KEYS = {
    "tokenizer": ("lambda_rec", "lambda_vel", "beta", "group_weights", "lambda_root_pos", "lambda_root_yaw"),
    "planner": ("p_drop_text", "p_drop_bev", "p_drop_both", "goal_weight", "goal_augment"),
    "refiner": ("lambda_r", "lambda_v"),
    "evaluator": (),
}


def _as_dict(cfg: Any) -> dict[str, Any]:
    if cfg is None:
        return {}
    return dict(cfg.to_dict()) if hasattr(cfg, "to_dict") else dict(cfg)


# Keys of older configs whose meaning changed: saying so beats a bare "unknown key".
_RETIRED = {
    "oracle_goal": "model.oracle_goal was renamed model.goal_input (the goal token is fed the goal head's "
                   "estimate in generation, the true target only in the oracle row)",
    "dead_threshold": "model.dead_threshold (a count per batch) was replaced by model.dead_fraction (a "
                      "fraction of the uniform share of tokens per code), which changes training: retrain "
                      "this tokenizer with a current config",
}


def _fields(cfg: Mapping[str, Any], table: Mapping[str, str], what: str) -> dict[str, Any]:
    unknown = set(cfg) - set(table) - _IGNORED
    retired = sorted(unknown & set(_RETIRED))
    if retired:
        raise ScemosError(f"{what} config: {_RETIRED[retired[0]]}")
    if unknown:
        raise ScemosError(f"{what} config: unknown keys {sorted(unknown)}; known: {sorted(table)}")
    out = {}
    for key, field in table.items():
        if key in cfg:
            value = cfg[key]
            out[field] = tuple(value) if isinstance(value, list) else value
    return out


def build_tokenizer(cfg: Any) -> MotionVQVAE:
    """MotionVQVAE from a block with the keys of TOKENIZER_KEYS and a `scene` sub-block (SCENE_KEYS)."""
    d = _as_dict(cfg)
    scene = d.pop("scene", {}) or {}
    return MotionVQVAE(**_fields(d, TOKENIZER_KEYS, "tokenizer"), **_fields(scene, SCENE_KEYS, "tokenizer.scene"))


def build_planner(cfg: Any) -> MotionPlanner:
    """MotionPlanner from a block with the keys of PLANNER_KEYS."""
    return MotionPlanner(**_fields(_as_dict(cfg), PLANNER_KEYS, "planner"))


def build_refiner(cfg: Any) -> TrajectoryRefiner:
    """TrajectoryRefiner from a block with the keys of REFINER_KEYS."""
    return TrajectoryRefiner(**_fields(_as_dict(cfg), REFINER_KEYS, "refiner"))


def build_evaluator(cfg: Any) -> MotionEvaluator:
    """MotionEvaluator from a block with the keys of EVALUATOR_KEYS."""
    return MotionEvaluator(**_fields(_as_dict(cfg), EVALUATOR_KEYS, "evaluator"))


BUILDERS: dict[str, Callable[[Any], Any]] = {
    "tokenizer": build_tokenizer, "planner": build_planner, "refiner": build_refiner, "evaluator": build_evaluator}
LOSSES: dict[str, Callable[..., Any]] = {
    "tokenizer": losses.tokenizer_loss, "planner": losses.planner_loss,
    "refiner": losses.refiner_loss, "evaluator": losses.evaluator_loss}


def build_model(kind: str, config: Any) -> Any:
    """The model of `kind` ∈ {tokenizer, planner, refiner, evaluator}.

    `config` is a whole experiment config (what `configs.load_config` returns, or a workdir's
    config.json): its `model` block, completed by the top-level blocks that decide the model (the
    tokenizer's `scene` block; the planner's `encoders.bev` and, through `model.loss.goal_weight`,
    its goal head), so every variant builds the model it trains. A bare model block (no `model`
    key) is built as it is.
    """
    if kind not in BUILDERS:
        raise ScemosError(f"unknown model kind {kind!r}; choose one of {sorted(BUILDERS)}")
    return BUILDERS[kind](model_block(kind, config))


def model_block(kind: str, config: Any) -> dict[str, Any]:
    """The block `build_model` builds `kind` from (see there); without the loss weights."""
    full = _as_dict(config)
    if not isinstance(full.get("model"), Mapping):
        return full
    block = dict(full["model"])
    loss = dict(block.pop("loss", None) or {})
    if kind == "tokenizer" and "scene" in full:
        scene = full["scene"]
        block["scene"] = {**dict(block.get("scene", {})), "repr": scene["repr"], "fusion": scene["fusion"],
                          "grid": int(scene["grid"])}
    if kind == "planner":
        if "encoders" in full:
            block["bev_encoder"] = "cnn" if full["encoders"]["bev"] == "cnn" else "features"
        # the goal head exists only where it is trained, so planners trained without it still load
        block["predict_goal"] = float(loss.get("goal_weight", 0.0) or 0.0) > 0
        view = str(full.get("encoders", {}).get("bev_view", "corner"))
        if block["predict_goal"] and view != "overhead":
            raise ScemosError(f"model.loss.goal_weight > 0 (the goal head) reads the overhead view as a map; "
                              f"encoders.bev_view is {view!r}: set it to 'overhead' or goal_weight to 0")
        if "data" in full and "bev_extent" in full["data"]:
            block["bev_extent"] = float(full["data"]["bev_extent"])
    return block


def build_loss(kind: str, loss_cfg: Any = None) -> Callable[..., Any]:
    """loss_fn(model, variables, batch, rng, train) with the weights of a `loss` block bound."""
    if kind not in LOSSES:
        raise ScemosError(f"unknown model kind {kind!r}; choose one of {sorted(LOSSES)}")
    d = _as_dict(loss_cfg)
    unknown = set(d) - set(LOSS_KEYS[kind])
    if unknown:
        raise ScemosError(f"{kind} loss config: unknown keys {sorted(unknown)}; known: {list(LOSS_KEYS[kind])}")
    return functools.partial(LOSSES[kind], **d)
