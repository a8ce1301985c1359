"""Loss functions of the four models, as pure functions of (model, variables, batch, rng, train).

Each returns (loss scalar float32, aux); differentiate with respect to variables["params"]. Batch
keys and shapes are listed in docs/models.md; the weights are keyword arguments (registry.build_loss
reads them from a config's `loss` block).
"""

from __future__ import annotations

from typing import Any, Mapping

import jax
import jax.numpy as jnp
import optax

from scemos_jax.errors import ScemosError
from scemos_jax.models.goal_locator import decode_goal, goal_cell, square_symmetry
from scemos_jax.motion import layout
from scemos_jax.motion.layout import GROUPS
from scemos_jax.motion.origin import MotionOrigin
from scemos_jax.motion.trajectory import decode_jax
from scemos_jax.rotations import wrap_angle

Batch = Mapping[str, jax.Array]


def _require(batch: Batch, keys: tuple[str, ...], what: str) -> None:
    missing = [k for k in keys if k not in batch]
    if missing:
        raise ScemosError(f"{what} batch lacks keys {missing}; it has {sorted(batch)}")


def smooth_l1(x: jax.Array) -> jax.Array:
    """Elementwise smooth-L1 (Huber, δ = 1): 0.5 x² where |x| < 1, else |x| − 0.5."""
    ax = jnp.abs(x)
    return jnp.where(ax < 1.0, 0.5 * x * x, ax - 0.5)


def _masked_mean(values: jax.Array, mask: jax.Array) -> jax.Array:
    """Mean of (B, T, C) over valid frames (mask (B, T)) and channels."""
    w = mask.astype(jnp.float32)[..., None]
    return (values * w).sum() / jnp.maximum(w.sum() * values.shape[-1], 1.0)


def scene_input(model: Any, batch: Batch) -> jax.Array | None:
    """The per-token scene array that `model.scene_repr` needs: batch["heightmap"], ["voxels"] or None."""
    key = {"heightmap": "heightmap", "voxel": "voxels", "none": None}[model.scene_repr]
    if key is None:
        return None
    _require(batch, (key,), f"tokenizer (scene.repr={model.scene_repr})")
    return batch[key]


def reconstruction_terms(recon: jax.Array, target: jax.Array, mask: jax.Array,
                         group_weights: Mapping[str, float] | None = None) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Smooth-L1 per feature group (mean within a group), combined as Σ w_g L_g / Σ w_g.

    group_weights None gives every group of motion.layout.GROUPS the weight 1. -> (loss, per-group).
    """
    weights = {name: 1.0 for name in GROUPS} if group_weights is None else dict(group_weights)
    unknown = set(weights) - set(GROUPS)
    if unknown:
        raise ScemosError(f"unknown feature groups in group_weights: {sorted(unknown)}; known: {list(GROUPS)}")
    err = smooth_l1(recon.astype(jnp.float32) - target.astype(jnp.float32))
    per_group = {name: _masked_mean(err[..., sl], mask) for name, sl in GROUPS.items()}
    total_w = sum(weights.values())
    loss = sum(weights[n] * per_group[n] for n in weights) / max(total_w, 1e-8)
    return loss, per_group


def velocity_term(recon: jax.Array, target: jax.Array, mask: jax.Array) -> jax.Array:
    """Smooth-L1 between consecutive-frame differences of recon and target, over frame pairs both valid."""
    dr = recon[:, 1:] - recon[:, :-1]
    dt = target[:, 1:] - target[:, :-1]
    pair = mask[:, 1:] * mask[:, :-1]
    return _masked_mean(smooth_l1(dr.astype(jnp.float32) - dt.astype(jnp.float32)), pair)


def _safe_norm(v: jax.Array) -> jax.Array:
    """‖v‖ over the last axis with a zero (not NaN) gradient at v = 0."""
    sq = jnp.sum(v * v, axis=-1)
    positive = sq > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, sq, 1.0)), 0.0)


def root_trajectory_terms(recon: jax.Array, target: jax.Array, mask: jax.Array, mean: jax.Array,
                          std: jax.Array, fps: float) -> tuple[jax.Array, jax.Array]:
    """Mean distance (metres) and heading error (radians) between the integrated roots of two windows.

    recon, target: normalised features (B, T, 263); mean, std: the normalisation stats, (263,) or
    (B, 263); both windows are integrated from the same origin (motion.trajectory.decode_jax), so a
    velocity error counts by the drift it causes over the rest of the window, not once per frame.
    -> (mean ‖Δ(x, z)‖ over valid frames, mean |wrap(Δyaw)| over valid frames).
    """
    lo, hi = layout.ROOT_YAW_VEL.start, layout.ROOT_PLANAR_VEL.stop  # the three integrated channels
    mean = jnp.asarray(mean, jnp.float32)[..., None, lo:hi]
    std = jnp.asarray(std, jnp.float32)[..., None, lo:hi]
    zero = jnp.zeros(recon.shape[:1], jnp.float32)
    origin = MotionOrigin(x=zero, z=zero, yaw=zero)

    def integrate(z):
        vel = z[..., lo:hi].astype(jnp.float32) * std + mean
        return decode_jax(vel[..., 0], vel[..., 1:3], origin, fps)

    (yaw_r, xz_r), (yaw_t, xz_t) = integrate(recon), integrate(target)
    w = mask.astype(jnp.float32)
    denom = jnp.maximum(w.sum(), 1.0)
    pos = jnp.sum(_safe_norm(xz_r - xz_t) * w) / denom
    yaw = jnp.sum(jnp.abs(wrap_angle(yaw_r - yaw_t)) * w) / denom
    return pos, yaw


def tokenizer_loss(model: Any, variables: Mapping[str, Any], batch: Batch, rng: jax.Array, train: bool,
               lambda_rec: float = 1.0, lambda_vel: float = 0.5, beta: float = 0.1,
               group_weights: Mapping[str, float] | None = None, lambda_root_pos: float = 0.0,
               lambda_root_yaw: float = 0.0, fps: float | None = None) -> tuple[jax.Array, tuple[dict, Any]]:
    """λ_rec·rec + λ_vel·vel + β·commit + λ_root_pos·root_pos + λ_root_yaw·root_yaw.

    variables {"params", "codebook"} -> (loss, (metrics, codebook)). The root terms (see
    `root_trajectory_terms`; metres and radians) run when a weight is > 0 and then need
    batch["norm_mean"], batch["norm_std"] ((263,) or (B, 263)) and the model frame rate `fps`.
    With train=True the codebook's EMA update runs (rng feeds the dead-code reset) and the returned
    codebook state is the updated one; otherwise it is variables["codebook"] unchanged.
    """
    _require(batch, ("motion",), "tokenizer")
    motion = batch["motion"]
    mask = batch.get("mask")
    mask = jnp.ones(motion.shape[:2], jnp.float32) if mask is None else mask.astype(jnp.float32)
    if train:
        (recon, aux), state = model.apply(variables, motion, scene_input(model, batch), mask, train=True,
                                          rngs={"reset": rng}, mutable=["codebook"])
        codebook = state["codebook"]
    else:
        recon, aux = model.apply(variables, motion, scene_input(model, batch), mask, train=False)
        codebook = variables["codebook"]
    rec, per_group = reconstruction_terms(recon, motion, mask, group_weights)
    vel = velocity_term(recon, motion, mask)
    loss = lambda_rec * rec + lambda_vel * vel + beta * aux["commit_loss"]
    metrics = {"rec": rec, "vel": vel, "commit": aux["commit_loss"],
               "perplexity": aux["perplexity"], "usage": aux["usage"],
               **{f"rec_{name}": v for name, v in per_group.items()}}
    if lambda_root_pos > 0 or lambda_root_yaw > 0:
        _require(batch, ("norm_mean", "norm_std"), "tokenizer (root trajectory loss)")
        if fps is None:
            raise ScemosError("the tokenizer's root trajectory loss needs fps (the model frame rate)")
        pos, yaw = root_trajectory_terms(recon, motion, mask, batch["norm_mean"], batch["norm_std"], float(fps))
        loss = loss + lambda_root_pos * pos + lambda_root_yaw * yaw
        metrics.update(root_pos_m=pos, root_yaw_rad=yaw)
    metrics["loss"] = loss
    return loss, (metrics, codebook)


def draw_condition_drops(rng: jax.Array, batch_size: int, p_drop_text: float, p_drop_bev: float,
                         p_drop_both: float = 0.0) -> tuple[jax.Array, jax.Array]:
    """Per-sample drops for classifier-free guidance training -> two (B,) bool: both conditions
    together with p_drop_both (the branch guidance subtracts), else each independently."""
    kt, kb, kj = jax.random.split(rng, 3)
    both = jax.random.bernoulli(kj, p_drop_both, (batch_size,))
    return (both | jax.random.bernoulli(kt, p_drop_text, (batch_size,)),
            both | jax.random.bernoulli(kb, p_drop_bev, (batch_size,)))


def goal_errors(pred: jax.Array, goal: jax.Array, weight: jax.Array, reference: jax.Array) -> dict:
    """Mean body-frame position error (m) and length error (s) of `pred` (B, 3) against `goal` (B, 3)
    over rows of `weight` (B,), and the same for the constant `reference` (3,) (the chance level)."""
    denom = jnp.maximum(weight.sum(), 1.0)

    def errors(p):
        metres = jnp.linalg.norm(p[:, :2] - goal[:, :2], axis=-1)
        return (metres * weight).sum() / denom, (jnp.abs(p[:, 2] - goal[:, 2]) * weight).sum() / denom

    err_m, err_s = errors(pred)
    chance_m, chance_s = errors(jnp.broadcast_to(reference, goal.shape))
    return {"goal_err_m": err_m, "goal_chance_m": chance_m, "goal_err_s": err_s, "goal_chance_s": chance_s}


def goal_head_loss(maps: Mapping[str, jax.Array], goal: jax.Array, weight: jax.Array,
                   extent: float) -> tuple[jax.Array, dict]:
    """The goal head's loss over rows of `weight` (B,): cross-entropy of the cell holding the true
    span end `goal` (B, 3) (left m, forward m, seconds) + smooth-L1 of that cell's offset (cell units)
    + smooth-L1 of the remaining seconds. -> (loss, {"goal_cell_acc", "goal_cell_ce"})."""
    n = maps["logits"].shape[1]
    grid = int(round(n ** 0.5))
    cell, offset = goal_cell(goal[:, :2], grid, extent)
    denom = jnp.maximum(weight.sum(), 1.0)
    ce = optax.softmax_cross_entropy_with_integer_labels(maps["logits"], cell)
    pred_offset = jnp.take_along_axis(maps["offset"], cell[:, None, None], axis=1)[:, 0]
    per_row = ce + smooth_l1(pred_offset - offset).sum(-1) + smooth_l1(maps["seconds"] - goal[:, 2])
    acc = (jnp.argmax(maps["logits"], -1) == cell).astype(jnp.float32)
    return (per_row * weight).sum() / denom, {"goal_cell_acc": (acc * weight).sum() / denom,
                                              "goal_cell_ce": (ce * weight).sum() / denom}


# goal_augment -> the symmetries drawn from (goal_locator.square_symmetry's k): "mirror" flips the
# columns only, so the view stays heading-up; "square" also turns it
GOAL_AUGMENTS = {"none": (0,), "mirror": (0, 2), "square": tuple(range(8))}


def planner_loss(model: Any, variables: Mapping[str, Any], batch: Batch, rng: jax.Array, train: bool,
                 p_drop_text: float = 0.1, p_drop_bev: float = 0.1, p_drop_both: float = 0.0,
                 goal_weight: float = 0.0, goal_augment: str = "none") -> tuple[jax.Array, dict]:
    """Cross-entropy over loss_mask, with accuracy, + goal_weight · the goal head's loss (goal_head_loss)
    against batch["goal"] (B, 3). Condition drops: batch["drop_text"/"drop_bev"] if present, else drawn
    (draw_condition_drops) when training, else none. A planner with a goal input reads the true goal
    (dropped with the BEV). `goal_augment` (training only): the goal head reads each row's view
    mirrored left-right at random ("mirror") or turned and mirrored by any of the square's 8 symmetries
    ("square"), its goal moved with it (goal_locator.square_symmetry); "none" leaves it; the plan's
    rows are untouched. -> (loss, metrics); with a goal head the metrics carry goal_errors against
    the batch's mean goal (a stand-in for chance)."""
    _require(batch, ("tokens", "targets", "loss_mask", "text", "text_mask"), "planner")
    if goal_augment not in GOAL_AUGMENTS:
        raise ScemosError(f"model.loss.goal_augment must be one of {sorted(GOAL_AUGMENTS)}, got {goal_augment!r}")
    if goal_augment != "none" and model.bev_encoder != "cnn":
        raise ScemosError("model.loss.goal_augment turns the overhead image; it needs bev_encoder 'cnn'")
    if goal_weight > 0:
        _require(batch, ("goal",), "planner (loss.goal_weight > 0)")
        if not getattr(model, "predict_goal", False):
            raise ScemosError("planner loss.goal_weight > 0 needs a planner built with predict_goal=True")
    bev = batch["bev_image"] if model.bev_encoder == "cnn" else batch.get("bev")
    if bev is None:
        raise ScemosError(f"planner batch needs {'bev_image' if model.bev_encoder == 'cnn' else 'bev'}")
    b = batch["tokens"].shape[0]
    rng_drop, rng_dropout = jax.random.split(rng)
    zeros = jnp.zeros((b,), bool)
    if "drop_text" in batch or "drop_bev" in batch:
        drop_text, drop_bev = batch.get("drop_text", zeros), batch.get("drop_bev", zeros)
    elif train:
        drop_text, drop_bev = draw_condition_drops(rng_drop, b, p_drop_text, p_drop_bev, p_drop_both)
    else:
        drop_text = drop_bev = zeros
    goal = batch.get("goal")
    if getattr(model, "goal_input", False) and goal is None:
        raise ScemosError("a planner with a goal input (model.goal_input) needs the batch key 'goal'")
    goal_xz = goal[:, :2] if getattr(model, "goal_input", False) else None
    with_goal = bool(getattr(model, "predict_goal", False))
    logits = model.apply(variables, batch["tokens"], batch["text"], batch["text_mask"], bev, drop_text, drop_bev,
                         train=train, goal_xz=goal_xz, rngs={"dropout": rng_dropout} if train else None)
    mask = batch["loss_mask"].astype(jnp.float32)
    targets = jnp.where(mask > 0, batch["targets"], 0)  # PAD targets are out of the head's range
    ce = optax.softmax_cross_entropy_with_integer_labels(logits, targets)
    denom = jnp.maximum(mask.sum(), 1.0)
    ce_loss = (ce * mask).sum() / denom
    acc = ((jnp.argmax(logits, -1) == targets) * mask).sum() / denom
    metrics = {"ce": ce_loss, "accuracy": acc, "tokens": mask.sum()}
    loss = ce_loss
    if goal is not None and with_goal:
        goal = goal.astype(jnp.float32)
        keep = batch.get("weight", jnp.ones((b,), jnp.float32)).astype(jnp.float32)
        head_bev = bev
        if train and goal_augment != "none":
            choices = jnp.asarray(GOAL_AUGMENTS[goal_augment])  # drops and dropout keep their keys
            k = choices[jax.random.randint(jax.random.fold_in(rng, 0x60A1), (b,), 0, len(choices))]
            head_bev, goal_lf = square_symmetry(bev, goal[:, :2], k)
            goal = jnp.concatenate([goal_lf, goal[:, 2:]], -1)
        maps = model.apply(variables, batch["text"], batch["text_mask"], head_bev, method="goal_maps")
        goal_loss, goal_metrics = goal_head_loss(maps, goal, keep, float(model.bev_extent))
        reference = (goal * keep[:, None]).sum(0) / jnp.maximum(keep.sum(), 1.0)
        metrics.update(goal_loss=goal_loss, **goal_metrics,
                       **goal_errors(decode_goal(maps, float(model.bev_extent)), goal, keep, reference))
        if goal_weight > 0:
            loss = loss + goal_weight * goal_loss
    metrics["loss"] = loss
    return loss, metrics


def refiner_loss(model: Any, variables: Mapping[str, Any], batch: Batch, rng: jax.Array, train: bool,
                 lambda_r: float = 1.0, lambda_v: float = 1.0) -> tuple[jax.Array, dict]:
    """λ_r·L1(v̂ − v) + λ_v·L1(Δv̂ − Δv) over valid frames (batch["mask"] optional). -> (loss, metrics)."""
    del rng, train  # the refiner has no stochastic layers
    _require(batch, ("motion", "trajectory"), "refiner")
    target = batch["trajectory"].astype(jnp.float32)
    mask = batch.get("mask")
    mask = jnp.ones(target.shape[:2], jnp.float32) if mask is None else mask.astype(jnp.float32)
    pred = model.apply(variables, batch["motion"]).astype(jnp.float32)
    l_vel = _masked_mean(jnp.abs(pred - target), mask)
    dp, dt = pred[:, 1:] - pred[:, :-1], target[:, 1:] - target[:, :-1]
    l_acc = _masked_mean(jnp.abs(dp - dt), mask[:, 1:] * mask[:, :-1])
    loss = lambda_r * l_vel + lambda_v * l_acc
    return loss, {"loss": loss, "l1_velocity": l_vel, "l1_delta": l_acc}


def evaluator_loss(model: Any, variables: Mapping[str, Any], batch: Batch, rng: jax.Array,
                   train: bool) -> tuple[jax.Array, dict]:
    """Symmetric InfoNCE between motion and text embeddings of the batch (pair i is the positive)."""
    _require(batch, ("motion", "text", "text_mask"), "evaluator")
    m, t, scale = model.apply(variables, batch["motion"], batch.get("mask"), batch["text"], batch["text_mask"],
                              train=train, rngs={"dropout": rng} if train else None)
    logits = scale * (m @ t.T)
    labels = jnp.arange(m.shape[0])
    l_mt = optax.softmax_cross_entropy_with_integer_labels(logits, labels).mean()
    l_tm = optax.softmax_cross_entropy_with_integer_labels(logits.T, labels).mean()
    loss = 0.5 * (l_mt + l_tm)
    acc = (jnp.argmax(logits, axis=1) == labels).mean()
    return loss, {"loss": loss, "accuracy_m2t": acc, "logit_scale": scale}
