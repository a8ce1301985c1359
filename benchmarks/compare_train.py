"""Our jitted train step against the PyTorch reference, eager and `torch.compile`d, in one process.

    .venv/bin/python benchmarks/compare_train.py --config experiments/tokenizer.py --batch-size 32
    .venv/bin/python benchmarks/compare_train.py --config experiments/planner.py --batch-size 32

All three train on the same random batches of the task's shapes. After compilation and a warm-up
step each (torch.compile compiles during its warm-up, timed as torch_compile_s), --rounds rounds
run every variant once, each timing --steps-per-repeat steps, the order rotated from one round to
the next so that no variant always runs first. Reported: the best and the median repeat of each,
the ratios ours/eager and ours/compiled, the load average before and after, the thread counts of
both runtimes and the FLOP accounting (XLA's cost analysis of our step and a hand count of the
matmul/conv FLOPs, see docs/performance.md). Parameter counts must match exactly, or the script
stops. XLA_FLAGS, if any, must be set in the environment (they are read at JAX start) and are
echoed in the record. One JSON line on stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

import jax
import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import torch_planner  # noqa: E402
import torch_tokenizer  # noqa: E402

from scemos_jax.bench.train import compile_synthetic_step, cpu_peak_flops  # noqa: E402
from scemos_jax.configs import load_config  # noqa: E402


def hand_flops_tokenizer(config, batch: int) -> dict:
    """Forward multiply-add FLOPs (2 per MAC) of the convs/denses/codebook distances, per step.

    Training ≈ 3 × forward (forward, input gradient, weight gradient) less the input gradient of the
    first conv, which nobody needs. Elementwise work (activations, losses, Adam) is left out.
    """
    m, t = config.model, int(config.data.window)
    w, d, k, c_in = int(m.width), int(m.code_dim), int(m.codebook_size), int(m.input_dim)
    g2 = int(config.scene.grid) ** 2
    stack = lambda frames: int(m.depth) * frames * w * w * (3 + 1)  # k3 dilated conv + k1 conv
    layers = {"enc_in": t * c_in * w * 3}
    frames = t
    for i in range(int(m.down_t)):
        frames //= 2
        layers[f"enc_down{i}"] = frames * w * w * 4
        layers[f"enc_stack{i}"] = stack(frames)
    layers["enc_out"] = frames * w * d * 3
    layers["codebook_distances"] = frames * d * k
    layers["dec_in"] = frames * d * w * 3
    layers["dec_fuse"] = frames * (w + g2) * w
    for i in range(int(m.down_t)):
        layers[f"dec_stack{i}"] = stack(frames)
        frames *= 2
        layers[f"dec_up{i}"] = frames * w * w * 3
    layers["dec_mid"] = frames * w * w * 3
    layers["dec_out"] = frames * w * c_in * 3
    fwd = {name: 2 * macs * batch for name, macs in layers.items()}
    forward = sum(fwd.values())
    # the codebook search has no gradient; the first conv needs no input gradient
    train = 3 * forward - 2 * fwd["codebook_distances"] - fwd["enc_in"]
    return {"forward_flops": forward, "train_flops": train, "per_layer_forward": fwd}


def hand_flops_planner(config, batch: int) -> dict:
    """Same accounting for the planner: BEV CNN, projections, blocks (with attention), head."""
    m = config.model
    w, layers_n, r = int(m.width), int(m.num_layers), int(m.mlp_ratio)
    n, lt, p_bev = int(config.data.sequence_tokens), int(config.data.text_len), int(m.num_bev_tokens)
    s = lt + p_bev + n
    cnn, size, cin = 0, int(config.data.bev_size), 3
    for wc in m.bev_cnn_widths:
        size = -(-size // 2)
        cnn += size * size * 9 * (cin * wc + wc * wc)
        cin = wc
    cnn += p_bev * cin * int(m.bev_cnn_dim)
    macs = {
        "bev_cnn": cnn,
        "cond_projections": lt * int(config.encoders.text_dim) * w + p_bev * int(m.bev_cnn_dim) * w + 2 * w * w,
        "blocks_dense": layers_n * s * (4 * w * w + 2 * r * w * w),
        "blocks_attention": layers_n * 2 * s * s * w,
        "head": n * w * (int(m.codebook_size) + 1),
    }
    fwd = {name: 2 * v * batch for name, v in macs.items()}
    forward = sum(fwd.values())
    first_conv = 2 * batch * (int(config.data.bev_size) // 2) ** 2 * 9 * 3 * int(m.bev_cnn_widths[0])
    return {"forward_flops": forward, "train_flops": 3 * forward - first_conv, "per_layer_forward": fwd}


def build_ours(config, batch_size: int):
    built = compile_synthetic_step(config, batch_size)
    compiled, batches, rng = built.compiled, built.batches, built.rng
    n_params = sum(int(np.prod(x.shape)) for x in jax.tree.leaves(built.state.params))
    state, host_batches, compile_s = built.state, built.host_batches, built.compile_s
    box = {"state": state, "i": 0}

    def run(steps: int) -> None:
        for _ in range(steps):
            box["state"], metrics = compiled(box["state"], batches[box["i"] % 2], rng)
            box["i"] += 1
        jax.block_until_ready((box["state"], metrics))

    return run, host_batches, n_params, compile_s, built.flops


REFERENCES = {"tokenizer": torch_tokenizer, "planner": torch_planner}


def build_theirs(config, host_batches, compiled: bool = False):
    """The PyTorch step on the same batches; `compiled`: the model wrapped in `torch.compile`
    (its default mode: forward and backward compiled, the optimiser step eager), which compiles
    on the first step."""
    if config.task not in REFERENCES:
        raise SystemExit(f"no torch reference for task {config.task!r}")
    model = REFERENCES[config.task].from_config(config)
    n_params = sum(p.numel() for p in model.parameters())
    if compiled:
        model = torch.compile(model)
    opt = config.optimizer
    if config.task == "tokenizer":
        loss = dict(config.model.loss.to_dict())
        one = torch_tokenizer.make_step(model, float(opt.lr), {k: float(loss[k]) for k in ("lambda_rec", "lambda_vel", "beta")})
    else:
        lc = config.model.loss
        one = torch_planner.make_step(model, float(opt.lr), float(opt.b1), float(opt.b2), float(opt.weight_decay),
                                      float(opt.clip_norm), float(lc.p_drop_text), float(lc.p_drop_bev))
    batches = [{k: torch.from_numpy(np.asarray(v)) for k, v in b.items()} for b in host_batches]
    box = {"i": 0}

    def run(steps: int) -> None:
        for _ in range(steps):
            one(batches[box["i"] % 2])
            box["i"] += 1

    return run, n_params


def timed(run, steps: int) -> float:
    t0 = time.perf_counter()
    run(steps)
    return (time.perf_counter() - t0) / steps


def commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


VARIANTS = ("ours", "eager", "compiled")  # our jitted step, eager PyTorch, torch.compile'd PyTorch


def threads() -> dict:
    """Thread counts of both runtimes. XLA's CPU pool takes one thread per CPU this process may
    run on (its default, with no flag to change it here); torch's are its own defaults unless
    --torch-threads or OMP_NUM_THREADS set them."""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"cpus": cpus, "xla_intra_op": cpus, "torch_intra_op": torch.get_num_threads(),
            "torch_inter_op": torch.get_num_interop_threads(), "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="experiments/tokenizer.py")
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--rounds", "--repeats", type=int, default=3, dest="rounds",
                    help="interleaved rounds; each times every variant once (--repeats: its earlier name)")
    ap.add_argument("--steps-per-repeat", type=int, default=2)
    ap.add_argument("--only", default=",".join(VARIANTS), help=f"comma-separated subset of {','.join(VARIANTS)}")
    ap.add_argument("--torch-threads", type=int, default=0, help="torch intra-op threads (0: torch's default)")
    args = ap.parse_args(argv)
    active = [v for v in VARIANTS if v in args.only.split(",")]
    unknown = set(args.only.split(",")) - set(VARIANTS)
    if unknown or not active:
        raise SystemExit(f"--only takes a comma-separated subset of {','.join(VARIANTS)}, got {args.only!r}")
    if args.torch_threads:
        torch.set_num_threads(args.torch_threads)

    config = load_config(args.config, [f"--config.batch_size={args.batch_size}"])
    load_before = os.getloadavg()
    ours, host_batches, n_ours, compile_s, xla_flops = build_ours(config, args.batch_size)
    runners = {"ours": ours}
    for name in ("eager", "compiled"):
        if name in active:
            runners[name], n_theirs = build_theirs(config, host_batches, compiled=name == "compiled")
            if n_ours != n_theirs:
                raise SystemExit(f"parameter counts differ: ours {n_ours}, torch {n_theirs}")
    warmup_s = {name: timed(runners[name], 1) for name in active}  # torch.compile compiles here
    times: dict[str, list[float]] = {name: [] for name in active}
    for r in range(args.rounds):
        for name in active[r % len(active):] + active[:r % len(active)]:
            times[name].append(timed(runners[name], args.steps_per_repeat))
    hand = (hand_flops_tokenizer if config.task == "tokenizer" else hand_flops_planner)(config, args.batch_size)
    peak = cpu_peak_flops()
    record = {"config": args.config, "task": config.task, "batch_size": args.batch_size, "commit": commit(),
              "date": time.strftime("%Y-%m-%d"), "xla_flags": os.environ.get("XLA_FLAGS", ""),
              "threads": threads(), "torch_version": torch.__version__, "jax_version": jax.__version__,
              "params": n_ours, "compile_s": compile_s,
              "xla_flops_per_step": xla_flops, "hand_train_flops_per_step": hand["train_flops"],
              "hand_forward_flops_per_step": hand["forward_flops"], "peak_flops_per_s": peak["peak_flops_per_s"],
              "clock_hz": peak["clock_hz"], "cores": peak["cores"], "loadavg_before": load_before,
              "loadavg_after": os.getloadavg(), "rounds": args.rounds, "steps_per_repeat": args.steps_per_repeat}
    if "compiled" in active:
        record["torch_compile_s"] = warmup_s["compiled"]  # compilation and one step
    flops = xla_flops or hand["train_flops"]
    for name in active:
        best = min(times[name])
        record[f"{name}_step_s_all"] = times[name]
        record[f"{name}_samples_per_s"] = args.batch_size / best
        record[f"{name}_samples_per_s_median"] = args.batch_size / statistics.median(times[name])
        record[f"{name}_flops_per_s"] = flops / best
        record[f"{name}_peak_ratio"] = flops / best / peak["peak_flops_per_s"]
    for name in ("eager", "compiled"):
        if "ours" in active and name in active:
            record[f"ratio_{name}_best"] = record["ours_samples_per_s"] / record[f"{name}_samples_per_s"]
            record[f"ratio_{name}_median"] = (record["ours_samples_per_s_median"]
                                              / record[f"{name}_samples_per_s_median"])
    print(json.dumps(record))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
