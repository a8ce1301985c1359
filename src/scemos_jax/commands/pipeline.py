"""`scemos pipeline --config experiments/scemos.py:VARIANT --workdir W [--config.x=y]`: every stage in order."""

from __future__ import annotations

from scemos_jax.train import distributed

NAME = "pipeline"
HELP = "run every stage (prepare, tokenizer, tokenize, planner, refiner, evaluator, baselines, evaluate); reruns resume"
TAKES_CONFIG_OVERRIDES = True  # --config.KEY=VALUE applies to its config


def add_arguments(parser) -> None:
    parser.add_argument("--config", required=True, help="a pipeline config file or a shipped name, e.g. experiments/scemos.py:tiny or scemos:tiny")
    parser.add_argument("--workdir", required=True, help="the pipeline workdir (W/tokenizer, W/planner, ...)")
    parser.add_argument("--only", default=None, help="comma-separated stages to run (default: every stage not done)")
    parser.add_argument("--plan", action="store_true", help="print which stages would run or skip, and stop")
    parser.add_argument("--force", action="store_true",
                        help="a finished stage whose inputs changed: move its old folder aside and rerun")
    parser.add_argument("--workers", type=int, default=None, help="worker processes for `prepare`")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    distributed.add_arguments(parser)


def run(args) -> int:
    from scemos_jax.configs import load_config
    from scemos_jax.io_utils import check_writable
    from scemos_jax import workdir as layout
    from scemos_jax.pipeline import plan_stages, run_pipeline

    config = load_config(args.config, getattr(args, "config_overrides", []))
    if args.plan:
        for name, digest, status in plan_stages(config, args.workdir):
            print(f"stage {name}: {'skip (done)' if status == 'done' else 'run'} (hash {digest})")
        return 0
    distributed.initialize(args)  # before anything touches a JAX device
    only = [s.strip() for s in args.only.split(",")] if args.only else None
    check_writable(args.workdir, (layout.TOKENIZER, layout.PLANNER, layout.REFINER, layout.EVALUATOR,
                                  layout.BASELINES, layout.STAGES))  # not after the first stages
    log = (lambda line: print(line, flush=True)) if distributed.is_main() else (lambda line: None)
    results = run_pipeline(config, args.workdir, only=only, force=args.force, progress=not args.no_progress,
                           workers=args.workers, log=log)
    ran = [n for n, status in results if status == "ran"]
    print(f"pipeline: {len(ran)} stage(s) ran, {len(results) - len(ran)} skipped; workdir {args.workdir}")
    return 0
