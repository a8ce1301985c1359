"""`scemos bench train --config experiments/tokenizer.py --config.batch_size=32`: training throughput.

One record, two measurements of the same jitted step:

- the bare step (`step_*`): steady-state steps/s and samples/s of the compiled step alone on two
  fixed device batches (best of --repeats timed repeats after compilation), compile_s,
  flops_per_step from XLA's cost analysis, achieved FLOP/s and its ratio to the CPU's estimated
  peak (see `cpu_peak_flops`);
- the loop (`loop_*`): `train.loop.train` itself in a scratch workdir, as `scemos train` runs it
  (the grain data stream, host-to-device copies, metric intervals, logs), timed over as many
  steady-state steps, from the dataset when `data.root` is set, else from random batches of the
  task's shapes through the same kind of grain stream (`loop_data` says which).

`loop_over_step` = loop samples/s over the bare step's mean samples/s: what the input pipeline
and the loop's bookkeeping cost (1.0: nothing).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
import tempfile
import time
from typing import Any

import grain
import jax

HELP = "training throughput: the real loop (data included) beside the bare jitted step (steps/s, samples/s, FLOPs)"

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


def measure_step(config, repeats: int) -> dict:
    """The bare compiled step: `step_*` figures, compile time and the FLOP accounting."""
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
        "batch_size": batch_size, "step_samples_per_s": batch_size / best, "step_steps_per_s": 1.0 / best,
        "step_s": best, "step_s_all": times, "compile_s": compile_s, "flops_per_step": flops,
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


class _Clocked(grain.DatasetIterator):
    """A grain iterator that notes the time of every `next` (checkpointable as its parent)."""

    def __init__(self, parent, clock: list):
        super().__init__(parent)
        self.clock = clock

    def __next__(self):
        self.clock.append(time.perf_counter())
        return next(self._parent)

    def get_state(self):
        return self._parent.get_state()

    def set_state(self, state) -> None:
        self._parent.set_state(state)


def measure_loop(config, steps: int) -> dict:
    """`train.loop.train` over 2·steps + 1 updates with one log every `steps`: the first interval
    holds the compilation; the next `steps` updates, between two logs (each a device sync), are
    timed from the clock of the data stream. `loop_*` figures."""
    from scemos_jax.bench._random_batches import random_data
    from scemos_jax.features.cache import check_cache
    from scemos_jax.train.loop import train
    from scemos_jax.train.tasks import get_task

    from_dataset = bool(str(config.get("data", {}).get("root", "")))
    task = get_task(config)
    if from_dataset:
        check_cache(config)  # prepared, as `scemos train` requires
    else:
        task = get_task(config, data=random_data(task.batch_spec, seed=int(config.seed)))
    clock: list[float] = []
    make_data = task.make_data
    task = dataclasses.replace(task, make_data=lambda *a: _Clocked(make_data(*a), clock))
    steps = max(int(steps), 1)
    run = config.copy_and_resolve_references()
    with run.unlocked():
        run.total_steps, run.log_every = 2 * steps + 1, steps
        run.checkpoint_every, run.keep_checkpoints, run.eval_every = 2 * steps + 1, 1, 0
        run.plot_every_checkpoint = False
    # The loop's progress lines go to stdout, which carries the benchmark's JSON.
    with tempfile.TemporaryDirectory() as workdir, contextlib.redirect_stdout(sys.stderr):
        train(run, workdir, task, progress=False)
    # clock[0]: the batch that fixes the shapes (then rewound); clock[k]: the batch of update k.
    seconds = (clock[2 * steps + 1] - clock[steps + 1]) / steps
    batch_size = int(config.batch_size)
    return {"loop_data": "dataset" if from_dataset else "random", "loop_steps": steps,
            "loop_step_s": seconds, "loop_steps_per_s": 1.0 / seconds, "loop_samples_per_s": batch_size / seconds}


def measure(config, repeats: int) -> dict:
    """Both measurements in one record, and their ratio (against the bare step's mean)."""
    record = measure_step(config, repeats)
    record.update(measure_loop(config, max(int(repeats), 1) * STEPS_PER_REPEAT))
    mean_step_s = sum(record["step_s_all"]) / len(record["step_s_all"])
    record["loop_over_step"] = mean_step_s / record["loop_step_s"]
    return record


def run(args) -> list[dict]:
    from scemos_jax.configs import load_config

    spec = args.config or "tokenizer"
    config = load_config(spec, getattr(args, "config_overrides", []))
    record = measure(config, getattr(args, "repeats", 3))
    record["config"] = spec
    return [record]
