"""`scemos bench NAME`: throughput and latency measurements, one JSON line per result."""

from __future__ import annotations

import importlib
import json
import pkgutil

from scemos_jax import bench as _bench_pkg
from scemos_jax.errors import ScemosError

NAME = "bench"
HELP = "measure throughput and latency (one JSON line per result)"
TAKES_CONFIG_OVERRIDES = True  # --config.KEY=VALUE applies to its config


def _available() -> list[str]:
    return sorted(m.name for m in pkgutil.iter_modules(_bench_pkg.__path__) if not m.name.startswith("_"))


def add_arguments(parser) -> None:
    parser.add_argument("name", help=f"which benchmark: {', '.join(_available()) or '(none yet)'}")
    parser.add_argument("--config", default=None, help="experiments/FILE.py[:variant] for model benchmarks")
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats after warm-up (best is reported)")


def run(args) -> int:
    names = _available()
    if args.name not in names:
        raise ScemosError(f"unknown benchmark {args.name!r}; choose one of {', '.join(names)}")
    module = importlib.import_module(f"{_bench_pkg.__name__}.{args.name}")
    for record in module.run(args):
        print(json.dumps(record, sort_keys=True), flush=True)
    return 0
