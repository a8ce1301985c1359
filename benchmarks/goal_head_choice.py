"""Choice runs for the planner's goal head alone: does it find where the span ends in rooms it never saw?

Trains only the goal head (models/goal_locator.py) on the planner's training rows of a pipeline
workdir (the same draws as the planner: chunk starts inside annotations, navigation oversampled),
then scores every recorded chunk of the val and test splits against chance (always the train
split's mean goal), with two controls on the same chunks: the BEVs shuffled across chunks (the
head reads another room) and the texts shuffled (it is told another target). Navigation chunks
(the span end > 1 m away) are reported apart: they are the ones where the room decides the goal.
Intervals are 95 % bootstrap intervals over rooms (a room's chunks resampled together, as they are
not independent), paired for the differences.

    python benchmarks/goal_head_choice.py --config experiments/scemos.py:synthetic --workdir W \
        --data DATA --steps 1500 --out goal_head.json [--config.planner.model.goal_grid=16 ...]

W must hold a trained, tokenized tokenizer (`scemos pipeline --only prepare,tokenizer,tokenize`):
the planner rows are built from its tokens, although the goal head does not read them.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from scemos_jax.configs import load_config
from scemos_jax.train import input_pipeline
from chunk_rooms import planner_chunk_rooms
from scemos_jax.evaluate.intervals import paired_interval, ratio_interval
from scemos_jax.features.planner_samples import NAVIGATION_METRES
from scemos_jax.io_utils import atomic_write_text
from scemos_jax.models.goal_locator import GoalLocator, decode_goal
from scemos_jax.models.losses import goal_head_loss
from scemos_jax.model_configs import model_config
from scemos_jax.train.task_planner import train_goal_mean



def _split_arrays(cfg, split: str, batch: int) -> dict:
    keys = ("bev_image", "text", "text_mask", "goal", "weight")
    parts = {k: [] for k in keys}
    for b in input_pipeline.make_eval_iterator(cfg, "planner", batch, split=split):
        for k in keys:
            parts[k].append(np.asarray(b[k]))
    out = {k: np.concatenate(v) for k, v in parts.items()}
    keep = out.pop("weight") > 0
    rooms = planner_chunk_rooms(cfg, split)
    if len(rooms) != int(keep.sum()):
        raise SystemExit(f"{split}: {len(rooms)} records but {int(keep.sum())} chunks streamed")
    return {**{k: v[keep] for k, v in out.items()}, "room": rooms}


def _score(predict, data: dict, chance: np.ndarray, seed: int) -> dict:
    n = len(data["goal"])
    perm = np.random.default_rng(seed).permutation(n)
    runs = {"head": (data["bev_image"], data["text"], data["text_mask"]),
            "bev_shuffled": (data["bev_image"][perm], data["text"], data["text_mask"]),
            "text_shuffled": (data["bev_image"], data["text"][perm], data["text_mask"][perm])}
    goal = data["goal"]
    nav = np.hypot(goal[:, 0], goal[:, 1]) > NAVIGATION_METRES
    rooms = sorted(set(data["room"][nav]))
    out = {"chunks": int(n), "navigation_chunks": int(nav.sum()), "navigation_rooms": len(rooms)}

    def per_room(values):  # (num, den) per room over its navigation chunks
        num = np.array([values[nav & (data["room"] == r)].sum() for r in rooms], np.float64)
        den = np.array([(nav & (data["room"] == r)).sum() for r in rooms], np.float64)
        return num, den

    errors = {"chance": np.hypot(*(goal[:, :2] - chance[:2]).T)}
    seconds = {"chance": np.abs(chance[2] - goal[:, 2])}
    for name, (bev, text, mask) in runs.items():
        pred = np.concatenate([np.asarray(predict(bev[i:i + 64], text[i:i + 64], mask[i:i + 64]))
                               for i in range(0, n, 64)])
        errors[name] = np.hypot(*(pred[:, :2] - goal[:, :2]).T)
        seconds[name] = np.abs(pred[:, 2] - goal[:, 2])
    for name, err in errors.items():
        out[name] = {"err_m": float(err.mean()), "err_s": float(seconds[name].mean()),
                     "nav_err_m": ratio_interval(*per_room(err)),
                     "nav_within_1m": ratio_interval(*per_room((err < 1.0).astype(float)))}
    out["head_minus"] = {
        other: {"nav_within_1m": paired_interval(*per_room((errors["head"] < 1.0).astype(float)),
                                                 *per_room((errors[other] < 1.0).astype(float))),
                "nav_err_m": paired_interval(*per_room(errors["head"]), *per_room(errors[other]))}
        for other in ("chance", "bev_shuffled", "text_shuffled")}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", required=True)
    ap.add_argument("--workdir", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True)
    args, overrides = ap.parse_known_args(argv)
    config = load_config(args.config, [f"--config.data.root={args.data}", *overrides])
    cfg = model_config(config, "planner", args.workdir)
    m = cfg.model
    extent = float(cfg.data.bev_extent)
    head = GoalLocator(tuple(m.goal_widths), int(m.goal_grid))
    it = input_pipeline.make_train_iterator(cfg, "planner", args.batch)
    first = next(it)

    def view(b):
        return jnp.asarray(b, jnp.float32) / 255.0 - 0.5

    params = head.init(jax.random.key(args.seed), view(first["bev_image"]), first["text"], first["text_mask"])["params"]
    sched = optax.warmup_cosine_decay_schedule(0.0, args.lr, min(100, args.steps // 10), args.steps)
    opt = optax.chain(optax.clip_by_global_norm(1.0), optax.adamw(sched, weight_decay=1e-4))
    state = opt.init(params)

    @jax.jit
    def step(params, state, bev, text, mask, goal):
        def loss(p):
            maps = head.apply({"params": p}, view(bev), text, mask)
            return goal_head_loss(maps, goal, jnp.ones(goal.shape[0]), extent)
        (value, metrics), grads = jax.value_and_grad(loss, has_aux=True)(params)
        updates, state = opt.update(grads, state, params)
        return optax.apply_updates(params, updates), state, value, metrics

    t0, log = time.time(), []
    batch = first
    for i in range(args.steps):
        params, state, value, metrics = step(params, state, batch["bev_image"], batch["text"], batch["text_mask"],
                                             batch["goal"])
        if (i + 1) % max(1, args.steps // 10) == 0:
            log.append({"step": i + 1, "loss": float(value), "cell_acc": float(metrics["goal_cell_acc"]),
                        "seconds": round(time.time() - t0, 1)})
            print(json.dumps(log[-1]), file=sys.stderr, flush=True)
        batch = next(it)

    predict = jax.jit(lambda b, t, k: decode_goal(head.apply({"params": params}, view(b), t, k), extent))
    chance = train_goal_mean(cfg)
    result = {"args": vars(args), "overrides": overrides, "goal_grid": int(m.goal_grid),
              "goal_widths": list(m.goal_widths), "train_seconds": round(time.time() - t0, 1), "log": log,
              "chance_goal": chance.tolist(),
              "splits": {s: _score(predict, _split_arrays(cfg, s, 64), chance, args.seed) for s in ("val", "test")}}
    atomic_write_text(args.out, json.dumps(result, indent=1))
    print(json.dumps(result["splits"], indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
