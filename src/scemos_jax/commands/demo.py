"""`scemos demo`: the main job on the built-in procedural data (what `make demo` runs).

Each step is a regular `scemos` subcommand, so the demo shows exactly what a user would type. Steps
whose outputs already exist are skipped, so a second `make demo` is fast.
"""

from __future__ import annotations

import os
import time

from scemos_jax.io_utils import atomic_write_json

NAME = "demo"
HELP = "make a small procedural dataset, validate it and render previews (runs/demo)"


def add_arguments(parser) -> None:
    parser.add_argument("--out", default="runs/demo", help="output folder (default runs/demo)")
    parser.add_argument("--scenes", type=int, default=6, help="procedural scenes to make")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--previews", type=int, default=3, help="sequences to render as video")


def _step(title: str, argv: list[str]) -> None:
    from scemos_jax.cli import main
    from scemos_jax.errors import ScemosError

    print(f"\n== {title}: scemos {' '.join(argv)}", flush=True)
    t0 = time.perf_counter()
    code = main(argv)
    if code != 0:
        raise ScemosError(f"step '{title}' failed (exit code {code})")
    print(f"== {title}: done in {time.perf_counter() - t0:.1f} s", flush=True)


def run(args) -> int:
    from scemos_jax.data import open_dataset

    out = os.path.abspath(args.out)
    data = os.path.join(out, "data")
    os.makedirs(out, exist_ok=True)
    if not os.path.exists(os.path.join(data, "dataset.json")):
        _step("synthesise", ["synth", "--out", data, "--scenes", str(args.scenes), "--seed", str(args.seed)])
    else:
        print(f"== synthesise: {data} exists, skipped")
    _step("validate", ["check-data", data])

    ds = open_dataset(data)
    previews = os.path.join(out, "previews")
    os.makedirs(previews, exist_ok=True)
    written = []
    for seq in list(ds.sequences(split="test"))[: args.previews]:
        path = os.path.join(previews, f"{seq.id}.mp4")
        if not os.path.exists(path):
            _step(f"preview {seq.id}", ["preview", data, "--sequence", seq.id, "--out", path, "--max-seconds", "20"])
        written.append(path)
    summary = {"dataset": data, "previews": written}
    atomic_write_json(os.path.join(out, "demo.json"), summary, indent=2)
    print("\nDemo outputs:\n  " + "\n  ".join([data] + written))
    return 0
