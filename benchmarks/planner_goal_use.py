"""Does a goal-input planner use its goal? Teacher-forced cross-entropy of a trained planner on the
held-out chunks, given the true goal, the goal head's own estimate, and another chunk's goal.

If the planner reads the goal token, its cross-entropy on navigation chunks is lowest with the true
goal and clearly higher with a permuted one; the head's estimate should sit between them. The
same chunks, the same checkpoint, no condition dropped; 95 % bootstrap intervals over rooms.

    python benchmarks/planner_goal_use.py --workdir W/planner --split val --out use.json
"""

from __future__ import annotations

import argparse
import json

import jax
import jax.numpy as jnp
import numpy as np

from scemos_jax.train import input_pipeline
from chunk_rooms import planner_chunk_rooms
from scemos_jax.evaluate.intervals import paired_interval, ratio_interval
from scemos_jax.features.planner_samples import NAVIGATION_METRES
from scemos_jax.io_utils import atomic_write_text
from scemos_jax.models.registry import build_model
from scemos_jax.train.checkpoint import restore_model



def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workdir", required=True, help="a trained planner workdir (goal_input and a goal head)")
    ap.add_argument("--split", default="val")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    config, variables = restore_model(args.workdir, expected_task="planner")
    model = build_model("planner", config)
    if not (model.goal_input and model.predict_goal):
        raise SystemExit(f"{args.workdir}: the planner needs model.goal_input and a goal head")
    params = {"params": variables["params"]}

    @jax.jit
    def per_row_ce(batch, goal_xz):
        bev = batch["bev_image"] if model.bev_encoder == "cnn" else batch["bev"]
        logits = model.apply(params, batch["tokens"], batch["text"], batch["text_mask"], bev, goal_xz=goal_xz)
        mask = batch["loss_mask"]
        targets = jnp.where(mask > 0, batch["targets"], 0)
        logp = jax.nn.log_softmax(logits, -1)
        ce = -jnp.take_along_axis(logp, targets[..., None], -1)[..., 0]
        return (ce * mask).sum(-1), mask.sum(-1)

    locate = jax.jit(lambda b: model.apply(params, b["text"], b["text_mask"],
                                           b["bev_image"] if model.bev_encoder == "cnn" else b["bev"],
                                           method="locate"))
    rng = np.random.default_rng(args.seed)
    sums = {k: [] for k in ("true", "head", "permuted")}
    counts, goals = [], []
    for batch in input_pipeline.make_eval_iterator(config, "planner", 32, split=args.split):
        keep = np.asarray(batch["weight"]) > 0
        b = {k: jnp.asarray(v) for k, v in batch.items()}
        true = b["goal"][:, :2]
        perm = rng.permutation(int(keep.sum()))
        permuted = np.asarray(true).copy()
        permuted[np.flatnonzero(keep)] = permuted[np.flatnonzero(keep)[perm]]
        for name, g in (("true", true), ("head", locate(b)[:, :2]), ("permuted", jnp.asarray(permuted))):
            ce, n = per_row_ce(b, g)
            sums[name].append(np.asarray(ce)[keep])
        counts.append(np.asarray(n)[keep])
        goals.append(np.asarray(batch["goal"])[keep])
    ce = {k: np.concatenate(v) for k, v in sums.items()}
    n = np.concatenate(counts)
    goal = np.concatenate(goals)
    room = planner_chunk_rooms(config, args.split)[:len(n)]
    nav = np.hypot(goal[:, 0], goal[:, 1]) > NAVIGATION_METRES
    out = {"workdir": args.workdir, "split": args.split, "chunks": int(len(n)), "navigation_chunks": int(nav.sum())}
    for subset, sel in (("navigation", nav), ("all", np.ones_like(nav))):
        rooms = sorted(set(room[sel]))

        def per_room(values):
            return (np.array([values[sel & (room == r)].sum() for r in rooms]),
                    np.array([n[sel & (room == r)].sum() for r in rooms], np.float64))

        out[subset] = {k: ratio_interval(*per_room(v)) for k, v in ce.items()}  # CE per target token
        out[subset]["permuted_minus_true"] = paired_interval(*per_room(ce["permuted"]), *per_room(ce["true"]))
        out[subset]["head_minus_true"] = paired_interval(*per_room(ce["head"]), *per_room(ce["true"]))
    atomic_write_text(args.out, json.dumps(out, indent=1))
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
