"""`scemos bench generate`: latency of one 80-frame motion in one scene, split into its parts, with
and without the planner's key/value cache, with the streaming decoder and with the whole window
decoded per token (`window_decode_token_loop_s`), and motions/s for a batch of 32 scenes.

`planner_weights_floor_s`: the floor of the planner's part of the token loop on this machine, the
time of bare matrix-vector products over the very weights a cached planner step reads (every
transformer block and the head, one product per kernel, the guided rows), times the tokens of one
motion. At paper size those weights are about 100 MB of float32 per token, so the step is bound by
memory bandwidth, not FLOPs; the gap between `token_loop_s` and this floor is what the loop itself
(attention over the cache, sampling, the decoder, the host) adds.

Models: experiments/{tokenizer,planner,refiner}.py at the variant of `--config` (default "paper"; e.g.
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


def per_token_kernels(planner_params) -> list[np.ndarray]:
    """The kernels a cached planner step multiplies by (every transformer block's, the head's), as
    (in, out) matrices: DenseGeneral's (in, heads, head_dim) and (heads, head_dim, out) flattened."""
    kernels = []
    for path, leaf in jax.tree_util.tree_flatten_with_path(planner_params)[0]:
        names = [str(getattr(k, "key", k)) for k in path]
        if names[-1] == "kernel" and (names[0].startswith("blocks_") or names[0] == "head"):
            w = np.asarray(leaf, np.float32)
            in_dim = w.shape[0] if names[-2] != "out" else int(np.prod(w.shape[:-1]))
            kernels.append(w.reshape(in_dim, -1))
    return kernels


def planner_weights_floor_s(planner_params, rows: int, tokens: int, repeats: int) -> float:
    """Seconds for `tokens` rounds of x @ W, x of `rows` rows, over `per_token_kernels`."""
    import jax.numpy as jnp

    kernels = [jnp.asarray(w) for w in per_token_kernels(planner_params)]
    xs = [jnp.ones((rows, w.shape[0]), jnp.float32) for w in kernels]
    products = jax.jit(lambda ws, xs: sum(jnp.sum(x @ w) for x, w in zip(xs, ws)))
    seconds, _ = _best(lambda: jax.block_until_ready(products(kernels, xs)), max(3, repeats * 3))
    return seconds * tokens


def run(args) -> list[dict]:
    from scemos_jax.bench.sensing import bench_room
    from scemos_jax.generate import Ablations, generate
    from scemos_jax.bench._random_models import random_models

    variant = _variant(getattr(args, "config", None))
    repeats = int(getattr(args, "repeats", 3) or 3)
    models = random_models(variant)
    room = bench_room()
    start, yaw = np.array([[0.0, 0.0]]), np.array([0.5])
    common = dict(frames=FRAMES, seed=0, stop_at_end=False)

    def one(no_cache=False, no_stream=False):
        return generate(models, [room], [TEXT], start, yaw, ablations=Ablations(no_cache=no_cache, no_stream=no_stream),
                        **common)[0].timing

    wall, timing = _best(one, repeats)
    _, timing_nc = _best(lambda: one(no_cache=True), max(1, repeats // 2))
    _, timing_ns = _best(lambda: one(no_stream=True), repeats)
    rooms = [bench_room() for _ in range(32)]
    rng = np.random.default_rng(0)
    starts = rng.uniform([-2.0, -1.5], [2.0, 1.5], size=(32, 2))
    yaws = rng.uniform(-np.pi, np.pi, size=32)
    batch_wall, _ = _best(lambda: generate(models, rooms, [TEXT] * 32, starts, yaws, **common), min(repeats, 2))
    rows = 2 if float(models.sampling.get("guidance_scale", 1.0)) != 1.0 else 1
    floor_s = planner_weights_floor_s(models.planner_params, rows, -(-FRAMES // int(models.tokenizer.frames_per_token)),
                                      repeats)
    return [{
        "name": "generate", "variant": variant, "frames": FRAMES, "fps": models.fps,
        "cfg_scale": float(models.sampling.get("guidance_scale", 1.0)), "device": jax.devices()[0].platform,
        "latency_s": wall, "token_loop_s": timing["token_loop_s"], "heightmap_s": timing["heightmap_s"],
        "bev_render_s": timing["bev_render_s"], "bev_encode_s": timing["bev_encode_s"],
        "text_s": timing["text_s"], "refiner_s": timing["refiner_s"], "projection_s": timing["projection_s"],
        "no_cache_token_loop_s": timing_nc["token_loop_s"],
        "window_decode_token_loop_s": timing_ns["token_loop_s"],
        "planner_weights_floor_s": floor_s,
        "batch32_s": batch_wall, "batch32_motions_per_s": 32.0 / batch_wall,
        "weights": "random", "encoders": models.encoders,
    }]
