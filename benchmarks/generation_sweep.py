"""Generation settings against navigation goal reach, on the validation rooms (never the test rooms).

    .venv/bin/python benchmarks/generation_sweep.py --workdir W --data DATA --seeds 2 \
        --settings "cfg_scale=2.5" "cfg_scale=1" "bev_every=5" "temperature=0.7" "top_k=10"

Each setting overrides keys of the pipeline config's `generate` block (cfg_scale, temperature,
top_k, greedy, bev_every, steer). Cases: the navigation cases of the validation split (the evaluation's
own case builder, `build_manifest(split="val")`), each run with --seeds paired seeds, every setting
on the same cases and seeds, with the goal head's goals and with the oracle goal (the annotation's
true end). Reported per setting: goal reach, on-target success (over the cases with an on-target
rule: sit, lie, step up) and the share of colliding frames, each as the report computes it (sums
over cases and seeds) with a 95 % bootstrap interval (cases resampled), and the paired difference
of goal reach to the first setting. One JSON line per setting.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from scemos_jax.configs import load_config
from scemos_jax.dataset import open_dataset
from scemos_jax.evaluate import intervals
from scemos_jax.evaluate.cases import annotation_end
from scemos_jax.evaluate.manifest import build_manifest
from scemos_jax.evaluate.runner import SceneCache, generate_cases, score_cases, seeded
from scemos_jax.generate import load_models


def parse_setting(text: str) -> dict:
    out = {}
    for part in filter(None, text.split(",")):
        key, _, value = part.partition("=")
        out[key.strip()] = json.loads(value)
    return out


def generate_block(config, setting: str):
    """The pipeline config's `generate` block with one setting's overrides ("key=value,key=value")."""
    gen = config.generate.copy_and_resolve_references()
    for key, value in parse_setting(setting).items():
        gen[key] = value
    return gen


def scores(models, ds, cases, gen, scenes, fps, goals=None) -> dict:
    """{metric: (num (n,), den (n,))} per case: goal reached and on target (den 0 where the case has
    no on-target rule: walk-to cases), colliding frames over frames."""
    s = score_cases(generate_cases(models, ds, cases, gen, progress=False, goals=goals), cases, scenes, fps)
    return {k: (np.array([x[k][0] for x in s], float), np.array([x[k][1] for x in s], float))
            for k in ("goal_reach", "on_target", "collision_share")}


def _rounded(summary: dict) -> list:
    return [None if summary[k] is None else round(summary[k], 3) for k in ("value", "low", "high")]


def add_arguments(ap: argparse.ArgumentParser, default_setting: str) -> None:
    """The options this script shares with benchmarks/navigation_paths.py."""
    ap.add_argument("--workdir", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--config", default="experiments/scemos.py:synthetic")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--settings", nargs="+", default=[default_setting])


def validation_navigation(args) -> tuple:
    """(config, navigation cases of the val split, dataset, SceneCache, models, each case's annotation end)."""
    config = load_config(args.config)
    fps, ev = float(config.data.fps), config.evaluate
    manifest = build_manifest(args.data, fps, 10_000, ev.max_frames, ev.min_frames, ev.seed, split="val")
    nav = [c for c in manifest["cases"] if c["stratum"] == "navigation"]
    ds = open_dataset(args.data)
    return (config, nav, ds, SceneCache(ds, float(ev.get("voxel", 0.02))), load_models(args.workdir),
            [annotation_end(ds, c) for c in nav])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(ap, "cfg_scale=2.5")
    ap.add_argument("--no-oracle", action="store_true", help="skip the oracle-goal runs")
    args = ap.parse_args(argv)

    config, nav, ds, scenes, models, ends = validation_navigation(args)
    fps = float(config.data.fps)
    base = None
    for text in args.settings:
        gen = generate_block(config, text)
        t0 = time.perf_counter()
        rows = {}
        for kind in ("head",) + (() if args.no_oracle else ("oracle",)):
            per_seed = [scores(models, ds, seeded(nav, k), gen, scenes, fps, goals=ends if kind == "oracle" else None)
                        for k in range(args.seeds)]
            rows[kind] = {m: tuple(np.sum([s[m][i] for s in per_seed], axis=0) for i in (0, 1))  # summed over seeds
                          for m in per_seed[0]}
        record = {"setting": text, "cases": len(nav), "rooms": len({c["scene"] for c in nav}), "seeds": args.seeds,
                  "seconds": round(time.perf_counter() - t0, 1)}
        for kind, metrics in rows.items():
            for name, (num, den) in metrics.items():
                record[f"{kind}_{name}"] = _rounded(intervals.ratio_interval(num, den))
        if base is None:
            base = rows
        else:
            record["head_goal_reach_minus_first"] = _rounded(
                intervals.paired_interval(*rows["head"]["goal_reach"], *base["head"]["goal_reach"]))
        print(json.dumps(record), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
