"""`scemos demo`: the main job on the built-in procedural data (what `make demo` runs).

make a small procedural dataset → validate it → run the whole pipeline (`experiments/scemos.py:demo`:
cache, tokenizer, tokens, planner, refiner, evaluator, the A1 baseline, evaluation) → generate
motions in held-out test scenes (.npz, .bvh, .mp4 each) → copy the report beside them.

Each step is a regular `scemos` subcommand, so the demo shows exactly what a user would type.
Finished steps are skipped (the pipeline resumes by itself), so a second `make demo` is fast.
"""

from __future__ import annotations

import os
import shutil
import time

from scemos_jax.errors import ScemosError

NAME = "demo"
HELP = "synthesise a small world, train every stage, evaluate and generate samples (runs/demo)"

# Instructions we prefer to show: the ones that make the scene matter.
_SHOWCASE_ACTIONS = ("sit", "lie", "step_up")


def add_arguments(parser) -> None:
    parser.add_argument("--out", default="runs/demo", help="output folder (default runs/demo)")
    parser.add_argument("--scenes", type=int, default=12, help="procedural scenes to make")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--samples", type=int, default=2, help="generated motions (one per test scene)")
    parser.add_argument("--config", default="scemos:demo", help="pipeline config: a file (experiments/scemos.py:demo) or a shipped name (scemos:demo)")


def _step(title: str, argv: list[str]) -> None:
    from scemos_jax.cli import main

    print(f"\n== {title}: scemos {' '.join(argv)}", flush=True)
    t0 = time.perf_counter()
    code = main(argv)
    if code != 0:
        raise ScemosError(f"step '{title}' failed (exit code {code})")
    print(f"== {title}: done in {time.perf_counter() - t0:.1f} s", flush=True)


def _showcase_instructions(dataset, count: int) -> list[tuple[str, str]]:
    """(scene id, instruction) for up to `count` test scenes, preferring scene-dependent actions."""
    picks = {}
    for seq in dataset.sequences(split="test"):
        for ann in seq.annotations:
            if ann.target is None:
                continue
            best = picks.get(seq.scene_id)
            rank = _SHOWCASE_ACTIONS.index(ann.action) if ann.action in _SHOWCASE_ACTIONS else len(_SHOWCASE_ACTIONS)
            if best is None or rank < best[0]:
                picks[seq.scene_id] = (rank, ann.text)
    return [(scene, text) for scene, (_, text) in sorted(picks.items())][:count]


def run(args) -> int:
    from scemos_jax import folder_safety
    from scemos_jax.commands.evaluate import is_report
    from scemos_jax.dataset import open_dataset

    out = os.path.abspath(args.out)
    data, work, samples = (os.path.join(out, name) for name in ("data", "work", "samples"))
    reports = [os.path.join(out, name) for name in ("report.json", "report.md")]
    # The report is copied into OUT at the end: refuse now, not after the run, a folder whose
    # report.* scemos did not write (data/, work/ and samples/ are checked by their own commands).
    folder_safety.refuse_overwrite(reports, ours=is_report(reports[0]), what="a demo folder", where=out)
    os.makedirs(out, exist_ok=True)
    if not os.path.exists(os.path.join(data, "dataset.json")):
        _step("synthesise", ["synth", "--out", data, "--scenes", str(args.scenes), "--seed", str(args.seed)])
    else:
        print(f"== synthesise: {data} exists, skipped")
    _step("validate", ["check-data", data])
    _step("pipeline", ["pipeline", "--config", args.config, "--workdir", work, f"--config.data.root={data}"])

    for name in ("report.json", "report.md"):
        shutil.copyfile(os.path.join(work, name), os.path.join(out, name))
    written = []
    for k, (scene, text) in enumerate(_showcase_instructions(open_dataset(data), args.samples)):
        prefix = os.path.join(samples, f"{scene}_seed{k}")
        if not os.path.exists(prefix + ".mp4"):
            _step(f"generate in {scene}", ["generate", "--workdir", work, "--data", data, "--scene", scene,
                                           "--text", text, "--frames", "120", "--seed", str(k), "--out", samples])
        written += [prefix + ext for ext in (".npz", ".bvh", ".mp4")]
    print("\nDemo outputs:\n  " + "\n  ".join([os.path.join(out, "report.md")] + written))
    return 0
