"""Frame strips of the evaluation's own navigation motions: which reached the target, which did not.

    .venv/bin/python benchmarks/case_strips.py --weights synthetic --data DATA \
        --manifest results/synthetic/report.manifest.json --out docs/images/run --successes 2 --failures 1

`scemos evaluate` generates its cases in batches of `generate.batch`, each batch seeded by its first
case, so re-generating one batch with the same models gives exactly the motions the report scored.
This walks the manifest's batches in order (paired seed --seed-index), scores every navigation
case with the evaluation's own rules, and writes a four-frame strip (`scemos generate --strip`'s
figure) of the first --successes that reach their target and the first --failures that do not
(and with --seated N the first N sit cases that end seated on the seat by the strict rule), plus `cases.json` with each pictured case's text, scores and start distance. One JSON line on stdout.
With --tally it goes on through every navigation case and adds, per action, how many reached the
goal and how many were on target (the report pools the actions of a stratum).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib

import numpy as np

from scemos_jax.configs import load_config
from scemos_jax.dataset import Annotation, open_dataset
from scemos_jax.evaluate.case_scores import score_case
from scemos_jax.evaluate.manifest import read_manifest
from scemos_jax.evaluate.runner import SceneCache, generate_cases, seeded
from scemos_jax.io_utils import atomic_write_text
from scemos_jax.viz.preview import render_motion_strip


def load(args):
    from scemos_jax.generate import load_exported, load_models
    from scemos_jax.generate.weights import resolve

    if args.weights:
        return load_exported(resolve(args.weights))
    return load_models(args.workdir)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--weights", help="exported weights folder or shipped release name")
    src.add_argument("--workdir", help="pipeline workdir")
    ap.add_argument("--data", required=True, help="the dataset the manifest was built on")
    ap.add_argument("--manifest", required=True, help="the evaluation's manifest (W/manifest.json or REPORT.manifest.json)")
    ap.add_argument("--config", default="experiments/scemos.py:synthetic", help="the pipeline config (its generate block)")
    ap.add_argument("--seed-index", type=int, default=0, help="which paired seed of the report")
    ap.add_argument("--successes", type=int, default=2)
    ap.add_argument("--failures", type=int, default=1)
    ap.add_argument("--seated", type=int, default=0, help="also the first N sit cases seated on target")
    ap.add_argument("--out", required=True, help="folder for the PNGs and cases.json")
    ap.add_argument("--tally", action="store_true", help="score every navigation case, per action")
    args = ap.parse_args(argv)

    config = load_config(args.config)
    gen = config.generate
    fps = float(config.data.fps)
    manifest = read_manifest(pathlib.Path(args.manifest))
    cases = seeded(manifest["cases"], args.seed_index)
    ds = open_dataset(args.data)
    scenes = SceneCache(ds, float(config.evaluate.get("voxel", 0.02)))
    models = load(args)
    batch = max(1, int(gen.get("batch", 8)))
    want = {True: args.successes, False: args.failures, "seated": args.seated}
    picked: list[dict] = []
    tally: dict = {}  # action -> [cases, goal reached, on-target cases, on target]
    os.makedirs(args.out, exist_ok=True)
    for b0 in range(0, len(cases), batch):
        group = cases[b0:b0 + batch]
        if not any(c["stratum"] == "navigation" for c in group):
            continue
        motions = generate_cases(models, ds, group, gen, progress=False)
        for case, joints in zip(group, motions):
            if case["stratum"] != "navigation":
                continue
            scores = score_case(joints, fps, scenes.inputs(case), scenes.sdf(case["scene"]))
            reached = bool(scores["goal_reach"][0])
            t = tally.setdefault(case["action"], [0, 0, 0, 0])
            t[0] += 1
            t[1] += int(reached)
            t[2] += int(scores["on_target"][1])
            t[3] += int(scores["on_target"][0])
            kind = "seated" if case["action"] == "sit" and scores["on_target"][0] and want["seated"] > 0 else reached
            if want[kind] <= 0:
                continue
            want[kind] -= 1
            scene = ds.scene(case["scene"])
            label = {"seated": "seated", True: "reached", False: "missed"}[kind]
            name = f"{label}_{case['id'].replace(':', '_')}"
            text = case["instructions"][0]
            render_motion_strip(joints, fps, os.path.join(args.out, f"{name}.png"), mesh=scene.raw,
                                objects=scene.objects, annotations=[Annotation(0, len(joints), text, "generated")],
                                size=(960, 480),
                                caption=f"{case['scene']} · case {case['id']} · seed {case['seed']}")
            picked.append({"png": f"{name}.png", "case": case["id"], "scene": case["scene"], "text": text,
                           "start_distance_m": case.get("start_distance"), "seed": case["seed"],
                           "goal_reach": reached, "on_target": scores["on_target"],
                           "contact": scores["contact"], "collision_share": scores["collision_share"]})
        if all(v <= 0 for v in want.values()) and not args.tally:
            break
    atomic_write_text(os.path.join(args.out, "cases.json"), json.dumps(picked, indent=1) + "\n")
    out = {"pictured": len(picked), "missing": {str(k): v for k, v in want.items()}, "out": args.out}
    if args.tally:
        out["by_action"] = {a: dict(zip(("cases", "goal_reached", "on_target_cases", "on_target"), v))
                            for a, v in sorted(tally.items())}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
