"""`scemos evaluate --workdir W [--out report.json] [--checkpoint latest|best]`: score a pipeline workdir
on its manifest (or `--weights DIR|NAME --data DATA --out report.json`: exported weights on any dataset)."""

from __future__ import annotations

NAME = "evaluate"
HELP = "generate for every manifest case, compute every metric, write report.json and report.md"
TAKES_CONFIG_OVERRIDES = True  # --config.KEY=VALUE applies to its config


def add_arguments(parser) -> None:
    models = parser.add_mutually_exclusive_group(required=True)
    models.add_argument("--workdir", help="a pipeline workdir (scemos pipeline)")
    models.add_argument("--weights", metavar="DIR|NAME",
                        help="exported weights (scemos export-weights), or the name of a shipped release; "
                             "needs --data and --out")
    parser.add_argument("--data", default=None, help="with --weights: the dataset to evaluate on (its test split)")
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


def _refuse_other_report(target) -> None:
    """report.json and report.md beside it: replace only a report scemos wrote."""
    import pathlib

    from scemos_jax import folder_safety

    target = pathlib.Path(target)
    folder_safety.refuse_overwrite([target, target.with_suffix(".md")], ours=is_report(target),
                                   what="a report", where=str(target.parent))


def _run_exported(args) -> int:
    """--weights: the pipeline config the export carries, on --data, the manifest beside the report."""
    import pathlib

    from scemos_jax import configs, folder_safety
    from scemos_jax.evaluate.runner import evaluate_exported
    from scemos_jax.generate.weights import Export, resolve
    from scemos_jax.io_utils import check_writable

    if not args.data or not args.out:
        raise configs.ScemosError("--weights needs --data DATA (the dataset to score on) and --out report.json")
    if args.checkpoint:
        raise configs.ScemosError("--checkpoint applies to --workdir; exported weights hold the checkpoint they "
                                  "were exported from (scemos export-weights --checkpoint)")
    folder = resolve(args.weights)
    config = Export(folder).pipeline_config()
    with config.unlocked():
        config.data.root = str(args.data)
    configs.apply_overrides(config, getattr(args, "config_overrides", []))
    target = pathlib.Path(args.out)
    folder_safety.check_apart(target.parent, {"--weights": str(folder)}, allow_contains=True)
    check_writable(target.parent)  # not after every case is scored
    _refuse_other_report(target)
    with folder_safety.target_lock(target):  # one writer of this report and its manifest
        report = evaluate_exported(folder, config, target, progress=not args.no_progress)
    print(f"report written to {target} ({report['manifest']['num_cases']} cases, weights {folder})")
    return 0


def run(args) -> int:
    import pathlib

    from scemos_jax import configs, folder_safety
    from scemos_jax.evaluate.runner import evaluate_workdir
    from scemos_jax.io_utils import check_writable
    from scemos_jax.model_configs import checkpoint_choice

    if args.weights:
        return _run_exported(args)
    if args.data:
        raise configs.ScemosError("--data applies to --weights; a workdir is evaluated on the dataset it trained on "
                                  "(--config.data.root=DATA to change it)")
    workdir = pathlib.Path(args.workdir)
    config = configs.config_from_workdir(workdir)  # the pipeline config W remembers
    configs.apply_overrides(config, getattr(args, "config_overrides", []))
    if "evaluate" not in config:
        raise configs.ScemosError(f"{workdir}/config.json is not a pipeline config (run `scemos pipeline` first)")
    which = args.checkpoint or checkpoint_choice(config)
    check_writable(pathlib.Path(args.out).parent if args.out else workdir)  # not after every case is scored
    if args.out:
        _refuse_other_report(args.out)
    with folder_safety.folder_lock(workdir):  # the manifest and report are written in W: one writer
        report = evaluate_workdir(workdir, config, out=args.out, progress=not args.no_progress, which=which)
    out = args.out or str(workdir / "report.json")
    print(f"report written to {out} ({report['manifest']['num_cases']} cases, {which} checkpoints)")
    return 0
