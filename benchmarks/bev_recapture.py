"""What a shorter BEV re-capture interval costs in generation: 8 motions of 240 frames (60 tokens) in
8 procedural rooms, random `planner:synthetic`-shaped weights at a 64 px overhead view, generated
with bev_every 20 (one window) and 5, each twice (the first of each compiles). One line per run
with the wall time and the loop's timing (bev_render_s: the renders; bev_encode_s: the BEV CNN, the
prefix and the context tokens re-fed after each re-capture).

    .venv/bin/python benchmarks/bev_recapture.py
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import sys
import time

import numpy as np


def main() -> None:
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
    import generate_workdir as gw  # a deterministic text featuriser: no MiniLM download or load

    from scemos_jax.sources.procedural.room import make_room
    from scemos_jax.generate import generate
    from scemos_jax.bench._random_models import random_models

    models = dataclasses.replace(random_models("synthetic", text_encoder=gw.HashedTextEncoder()), bev_size=64)
    rooms = [make_room(np.random.default_rng(i), f"room_{i}") for i in range(8)]
    rng = np.random.default_rng(0)
    starts = np.stack([r.random_free_spot(rng) for r in rooms])
    yaws = rng.uniform(-np.pi, np.pi, len(rooms))
    for every in (20, 5, 20, 5):
        t0 = time.perf_counter()
        [first, *_] = generate(models, rooms, "walk to the sofa", starts, yaws, frames=240, seed=0,
                               stop_at_end=False, bev_every=every)
        timing = {k: round(first.timing[k], 2) for k in ("token_loop_s", "bev_render_s", "bev_encode_s")}
        print(f"bev_every {every}: wall {time.perf_counter() - t0:.1f} s {timing} load {os.getloadavg()[0]:.1f}",
              flush=True)


if __name__ == "__main__":
    main()
