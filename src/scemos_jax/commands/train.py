"""`scemos train --config experiments/tokenizer.py:tiny --workdir W [--config.x=y ...]`: train one model."""

from __future__ import annotations

from scemos_jax.configs import load_config
from scemos_jax.errors import ScemosError
from scemos_jax.io_utils import check_writable
from scemos_jax.train import distributed

NAME = "train"
# The folders train() writes in WORKDIR (checkpoints, TensorBoard events, PNG curves).
TRAIN_FOLDERS = ("checkpoints", "events", "plots")
HELP = "train one model (tokenizer, planner, refiner or evaluator) from a config; reruns resume"
TAKES_CONFIG_OVERRIDES = True  # --config.KEY=VALUE applies to its config


def add_arguments(parser) -> None:
    parser.add_argument("--config", required=True, help="a config file experiments/FILE.py[:variant], or a shipped one by name, e.g. tokenizer:tiny")
    parser.add_argument("--workdir", required=True, help="folder for checkpoints, metrics.jsonl, events and plots")
    parser.add_argument("--force", action="store_true",
                        help="continue a workdir even though it was trained with a different config")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    distributed.add_arguments(parser)


def run(args) -> int:
    from scemos_jax.features.cache import check_cache
    from scemos_jax.train.loop import train
    from scemos_jax.train.tasks import get_task

    distributed.initialize(args)  # before anything touches a JAX device
    config = load_config(args.config, args.config_overrides)
    if not str(config.get("data", {}).get("root", "")):
        raise ScemosError("config.data.root is not set; pass --config.data.root=DATA")
    task = get_task(config)
    check_writable(args.workdir, TRAIN_FOLDERS)  # not after the first steps or checkpoint
    check_cache(config)  # the dataset is valid and prepared, also before the workdir is touched
    train(config, args.workdir, task, force=args.force, progress=not args.no_progress)
    return 0
