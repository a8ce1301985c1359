"""`scemos bench train --config experiments/vqvae.py --config.batch_size=32`: training throughput.

One record: steady-state samples_per_s (best of --repeats timed repeats after compilation, random
batches of the task's shapes), compile_s, flops_per_step from XLA's cost analysis, achieved FLOP/s
and its ratio to the CPU's estimated peak (see `cpu_peak_flops`). The step is the same jitted
function the training loop runs.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import os
import time

import jax

HELP = "training-step throughput of a model config (samples/s, FLOPs, fraction of peak)"

STEPS_PER_REPEAT = 3


def cpu_flags() -> set[str]:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def cpu_clock_hz() -> float:
    """The highest advertised clock: cpufreq's maximum where exposed, else /proc/cpuinfo's MHz."""
    try:
        with open("/sys/devices/system/cpu/cpu0/cpufreq/cpuinfo_max_freq") as f:
            return float(f.read()) * 1e3
    except (OSError, ValueError):
        pass
    mhz = []
    try:
        with open("/proc/cpuinfo") as f:
            mhz = [float(line.split(":")[1]) for line in f if line.startswith("cpu MHz")]
    except OSError:
        pass
    return max(mhz) * 1e6 if mhz else 2.0e9


def cpu_peak_flops() -> dict:
    """Peak fp32 FLOP/s = cores × clock × FLOPs per cycle per core, where FLOPs/cycle =
    2 FMA units × SIMD lanes (16 with AVX-512, 8 with AVX2/AVX) × 2 (an FMA is two FLOPs), or
    lanes × 2 without FMA. Cores are the CPUs this process may run on (hyper-threads count as cores,
    so the estimate is generous on SMT machines)."""
    flags = cpu_flags()
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    isa = "avx512" if "avx512f" in flags else "avx2" if "avx2" in flags else "avx" if "avx" in flags else "sse"
    lanes = {"avx512": 16, "avx2": 8, "avx": 8, "sse": 4}[isa]
    per_cycle = 2 * lanes * 2 if "fma" in flags else lanes * 2
    clock = cpu_clock_hz()
    return {"peak_flops_per_s": cores * clock * per_cycle, "cores": cores, "clock_hz": clock,
            "isa": isa + ("+fma" if "fma" in flags else ""), "flops_per_cycle_per_core": per_cycle}


def _flops(compiled) -> float | None:
    cost = compiled.cost_analysis()
    if isinstance(cost, (list, tuple)):
        cost = cost[0] if cost else None
    return float(cost["flops"]) if cost and "flops" in cost else None


@dataclasses.dataclass
class CompiledStep:
    """A train step compiled for random batches of the config's shapes (benchmarks only)."""

    task_name: str
    compiled: Any          # the AOT-compiled step: (state, batch, rng) -> (state, metrics)
    state: Any
    batches: list          # two device batches, alternated
    host_batches: list     # the same batches as numpy (for a reference implementation)
    rng: Any
    compile_s: float
    flops: float | None


def compile_synthetic_step(config, batch_size: int) -> CompiledStep:
    """Build the task's real train step on random batches of the right shapes and compile it."""
    from scemos_jax.train.loop import init_state, make_train_step
    from scemos_jax.train.optim import learning_rate_schedule, make_optimizer
    from scemos_jax.train.sharding import local_batch_size, make_mesh, replicate, shard_batch
    from scemos_jax.train.state import host_copy
    from scemos_jax.bench._random_batches import random_data
    from scemos_jax.train.tasks import get_task

    task = get_task(config)
    task = get_task(config, data=random_data(task.batch_spec, seed=int(config.seed)))
    mesh = make_mesh()
    it = task.make_data(config, local_batch_size(batch_size, mesh), jax.process_index(), jax.process_count())
    host_batches = [next(it) for _ in range(2)]
    batches = [shard_batch(b, mesh) for b in host_batches]
    total = int(config.total_steps)
    tx = make_optimizer(config.optimizer, total)
    state = init_state(config, task, tx, mesh, batches[0])
    rng = replicate(host_copy(state.rng), mesh)
    step = make_train_step(task, tx, learning_rate_schedule(config.optimizer, total), mesh)
    t0 = time.perf_counter()
    compiled = step.lower(state, batches[0], rng).compile()
    compile_s = time.perf_counter() - t0
    return CompiledStep(task.name, compiled, state, batches, host_batches, rng, compile_s, _flops(compiled))


def measure(config, repeats: int) -> dict:
    from scemos_jax.train.state import host_copy

    batch_size = int(config.batch_size)
    built = compile_synthetic_step(config, batch_size)
    compiled, batches, rng, compile_s, flops = built.compiled, built.batches, built.rng, built.compile_s, built.flops
    state, metrics = compiled(built.state, batches[1], rng)  # warm-up
    jax.block_until_ready(metrics)
    times = []
    for _ in range(max(int(repeats), 1)):
        t0 = time.perf_counter()
        for i in range(STEPS_PER_REPEAT):
            state, metrics = compiled(state, batches[i % 2], rng)
        jax.block_until_ready((state, metrics))
        times.append((time.perf_counter() - t0) / STEPS_PER_REPEAT)
    best = min(times)
    record = {
        "benchmark": "train", "task": built.task_name, "variant": str(config.get("variant", "")),
        "batch_size": batch_size, "samples_per_s": batch_size / best, "step_s": best,
        "step_s_all": times, "compile_s": compile_s, "flops_per_step": flops,
        "backend": jax.default_backend(), "device_count": jax.device_count(),
        "final_loss": float(host_copy(metrics["loss"])),
    }
    if flops:
        record["achieved_flops_per_s"] = flops / best
        if jax.default_backend() == "cpu":
            peak = cpu_peak_flops()
            record.update(peak)
            record["peak_ratio"] = record["achieved_flops_per_s"] / peak["peak_flops_per_s"]
    return record


def run(args) -> list[dict]:
    from scemos_jax.configs import load_config

    spec = args.config or "vqvae"
    config = load_config(spec, getattr(args, "config_overrides", []))
    record = measure(config, getattr(args, "repeats", 3))
    record["config"] = spec
    return [record]
