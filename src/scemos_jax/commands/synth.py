"""`scemos synth`: make the procedural dataset (rooms, motions, texts)."""

from __future__ import annotations

NAME = "synth"
HELP = "make the procedural dataset of rooms and motions (docs/synthetic_motions.md)"


def add_arguments(parser) -> None:
    parser.add_argument("--out", required=True, help="dataset folder to write")
    parser.add_argument("--scenes", type=int, default=100, help="number of rooms (default 100)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (same seed -> same bytes)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--sequences-per-scene", type=int, default=4, help="motion sequences per room")
    parser.add_argument("--train-sequences-per-scene", type=int, default=None,
                        help="motion sequences per train room (default: --sequences-per-scene); val and test "
                             "rooms keep theirs, so their cases do not change")
    parser.add_argument("--extra-train-scenes", type=int, default=0,
                        help="rooms added after the --scenes ones, all train; the first --scenes rooms, their "
                             "sequences and their split are the same as without (default 0)")
    parser.add_argument("--max-seconds", type=float, default=40.0, help="longest sequence, seconds")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing dataset at --out")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def run(args) -> int:
    from scemos_jax.sources.procedural.world import synthesize

    path = synthesize(args.out, num_scenes=args.scenes, seed=args.seed,
                      sequences_per_scene=args.sequences_per_scene, workers=args.workers,
                      progress=not args.no_progress, max_seconds=args.max_seconds, overwrite=args.overwrite,
                      train_sequences_per_scene=args.train_sequences_per_scene,
                      extra_train_scenes=args.extra_train_scenes)
    print(path)
    return 0
