"""`scemos evaluate --workdir W [--out report.json] [--checkpoint latest|best]`: score a pipeline workdir
on its manifest."""

from __future__ import annotations

NAME = "evaluate"
HELP = "generate for every manifest case, compute every metric, write report.json and report.md"
TAKES_CONFIG_OVERRIDES = True  # --config.KEY=VALUE applies to its config


def add_arguments(parser) -> None:
    parser.add_argument("--workdir", required=True, help="a pipeline workdir (scemos pipeline)")
    parser.add_argument("--out", default=None, help="report path (default W/report.json; report.md beside it)")
    parser.add_argument("--checkpoint", choices=("latest", "best"), default=None,
                        help="each model's newest checkpoint, or its best by validation loss (default: the "
                             "pipeline config's `checkpoint`, latest when it has none)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def is_report(path) -> bool:
    """A report.json that `scemos evaluate` wrote (its tables and manifest)."""
    from scemos_jax.folder_safety import read_json_object

    data = read_json_object(path)
    return data is not None and "table1" in data and "manifest" in data


def run(args) -> int:
    import pathlib

    from scemos_jax import configs, folder_safety
    from scemos_jax.evaluate.runner import evaluate_workdir
    from scemos_jax.io_utils import check_writable
    from scemos_jax.pipeline.blocks import checkpoint_choice

    workdir = pathlib.Path(args.workdir)
    config = configs.config_from_workdir(workdir)  # the pipeline config W remembers
    configs.apply_overrides(config, getattr(args, "config_overrides", []))
    if "evaluate" not in config:
        raise configs.ScemosError(f"{workdir}/config.json is not a pipeline config (run `scemos pipeline` first)")
    which = args.checkpoint or checkpoint_choice(config)
    check_writable(pathlib.Path(args.out).parent if args.out else workdir)  # not after every case is scored
    if args.out:  # report.json and report.md beside it: replace only a report scemos wrote
        target = pathlib.Path(args.out)
        folder_safety.refuse_overwrite([target, target.with_suffix(".md")], ours=is_report(target),
                                       what="a report", where=str(target.parent))
    with folder_safety.folder_lock(workdir):  # the manifest and report are written in W: one writer
        report = evaluate_workdir(workdir, config, out=args.out, progress=not args.no_progress, which=which)
    out = args.out or str(workdir / "report.json")
    print(f"report written to {out} ({report['manifest']['num_cases']} cases, {which} checkpoints)")
    return 0
