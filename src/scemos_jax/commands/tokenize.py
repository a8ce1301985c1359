"""`scemos tokenize --workdir W`: store a trained tokenizer's codes and reconstructions of every sequence."""

from __future__ import annotations

NAME = "tokenize"
HELP = "encode every sequence with the tokenizer trained in WORKDIR (codes + reconstructions, under W/tokens/)"
TAKES_CONFIG_OVERRIDES = True  # --config.KEY=VALUE applies to its config


def add_arguments(parser) -> None:
    parser.add_argument("--workdir", required=True, help="a trained VQ-VAE workdir")
    parser.add_argument("--batch", type=int, default=16, help="windows per encoder call")
    parser.add_argument("--checkpoint", choices=("latest", "best"), default="latest",
                        help="the newest checkpoint, or the best by validation loss (kept by eval_every > 0)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    from scemos_jax.train.tokens import tokenize_workdir
    from scemos_jax.errors import ScemosError

    if args.batch < 1:
        raise ScemosError(f"--batch must be a positive integer, got {args.batch}")
    out, built = tokenize_workdir(args.workdir, getattr(args, "config_overrides", []), args.batch,
                                  progress=not args.no_progress, which=args.checkpoint)
    print(f"tokens {'written to' if built else 'up to date in'} {out}")
    return 0
