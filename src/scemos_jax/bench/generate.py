"""`scemos bench generate`: latency of one 80-frame motion in one scene, split into its parts, with
and without the planner's key/value cache, with the streaming decoder and with the whole window
decoded per token (`window_decode_token_loop_s`), and motions/s for a batch of 32 scenes.

Models: experiments/{vqvae,planner,refiner}.py at the variant of `--config` (default "paper"; e.g.
`--config experiments/planner.py:tiny` takes "tiny"), random weights (timing only), MiniLM text.
The scene is `bench/sensing.bench_room()`; the batch uses 32 separate copies of it (32 tiles in
one Embree scene, 32 BEV renderers). Every number is the best of `--repeats` after a warm-up.
"""

from __future__ import annotations

import time

import jax
import numpy as np

HELP = "generation latency (token loop, height maps, BEV, refiner; with/without KV cache) and batch throughput"

FRAMES = 80
TEXT = "walk to the sofa and sit down"


def _variant(config: str | None) -> str:
    if not config:
        return "paper"
    return config.rpartition(":")[2] if ":" in config else "paper"


def _best(fn, repeats: int):
    fn()  # warm-up: compiles
    runs = []
    for _ in range(max(int(repeats), 1)):
        t = time.perf_counter()
        out = fn()
        runs.append((time.perf_counter() - t, out))
    return min(runs, key=lambda r: r[0])


def run(args) -> list[dict]:
    from scemos_jax.bench.sensing import bench_room
    from scemos_jax.generate import generate
    from scemos_jax.generate.random_models import random_models

    variant = _variant(getattr(args, "config", None))
    repeats = int(getattr(args, "repeats", 3) or 3)
    models = random_models(variant)
    room = bench_room()
    start, yaw = np.array([[0.0, 0.0]]), np.array([0.5])
    common = dict(frames=FRAMES, seed=0, stop_at_end=False)

    def one(no_cache=False, no_stream=False):
        return generate(models, [room], [TEXT], start, yaw, no_cache=no_cache, no_stream=no_stream, **common)[0].timing

    wall, timing = _best(one, repeats)
    _, timing_nc = _best(lambda: one(no_cache=True), max(1, repeats // 2))
    _, timing_ns = _best(lambda: one(no_stream=True), repeats)
    rooms = [bench_room() for _ in range(32)]
    rng = np.random.default_rng(0)
    starts = rng.uniform([-2.0, -1.5], [2.0, 1.5], size=(32, 2))
    yaws = rng.uniform(-np.pi, np.pi, size=32)
    batch_wall, _ = _best(lambda: generate(models, rooms, [TEXT] * 32, starts, yaws, **common), min(repeats, 2))
    return [{
        "name": "generate", "variant": variant, "frames": FRAMES, "fps": models.fps,
        "cfg_scale": float(models.sampling.get("guidance_scale", 1.0)), "device": jax.devices()[0].platform,
        "latency_s": wall, "token_loop_s": timing["token_loop_s"], "heightmap_s": timing["heightmap_s"],
        "bev_render_s": timing["bev_render_s"], "bev_encode_s": timing["bev_encode_s"],
        "text_s": timing["text_s"], "refiner_s": timing["refiner_s"],
        "no_cache_token_loop_s": timing_nc["token_loop_s"],
        "window_decode_token_loop_s": timing_ns["token_loop_s"],
        "batch32_s": batch_wall, "batch32_motions_per_s": 32.0 / batch_wall,
        "weights": "random", "encoders": models.encoders,
    }]
