"""`scemos prepare --config CFG [--config.data.root=DATA]`: fill the feature cache a config reads."""

from __future__ import annotations

NAME = "prepare"
HELP = "fill the feature cache beside the dataset (motion features, statistics, texts, BEVs)"
TAKES_CONFIG_OVERRIDES = True  # --config.KEY=VALUE applies to its config


def add_arguments(parser) -> None:
    parser.add_argument("--config", required=True, help="a config file experiments/FILE.py[:variant], or a shipped one by name: FILE[:variant]")
    parser.add_argument("--parts", default=None,
                        help="comma-separated parts (motion,heightmap,text,bev,bevfeat); default: what the "
                             "config's task reads")
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args) -> int:
    from scemos_jax import configs
    from scemos_jax.features import cache
    from scemos_jax.features.prepare import prepare
    from scemos_jax.errors import ScemosError
    from scemos_jax.io_utils import check_writable

    config = configs.load_config(args.config, getattr(args, "config_overrides", []))
    if not str(config.data.get("root", "")):
        raise ScemosError("config.data.root is not set; pass --config.data.root=DATA")
    check_writable(cache.cache_root(config))  # the cache is written beside the dataset
    parts = [p.strip() for p in args.parts.split(",")] if args.parts else None
    unknown = [p for p in parts or [] if p not in cache.PARTS]
    if unknown:
        raise ScemosError(f"unknown cache part(s) {', '.join(unknown)}; choose from {', '.join(cache.PARTS)}")
    done = prepare(config, parts, args.workers, progress=not args.no_progress, log=print)
    if all(v == "up to date" for v in done.values()):
        print("nothing to do: the cache is up to date")
    return 0
