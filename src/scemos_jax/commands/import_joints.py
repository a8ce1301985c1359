"""`scemos import-joints SRC --out DST [--fps F]`: import your own world joints (docs/import_joints.md)."""

from __future__ import annotations

import sys

NAME = "import-joints"
HELP = "import a folder of (T, 22, 3) world-joint .npy files, scene meshes and annotations"


def add_arguments(parser) -> None:
    parser.add_argument("src", metavar="SRC", help="folder with joints/, scenes/ or scene.obj, annotations.tsv, meta.json")
    parser.add_argument("--out", required=True, metavar="DST", help="dataset folder to create")
    parser.add_argument("--fps", type=float, default=None,
                        help="resample every sequence to this rate (default: keep each sequence's own fps)")
    parser.add_argument("--overwrite", action="store_true", help="replace DST if it exists (only once complete)")


def run(args) -> int:
    from scemos_jax.sources.importers.joints_folder import import_joints

    s = import_joints(args.src, args.out, fps=args.fps, overwrite=args.overwrite, progress=sys.stderr.isatty())
    print(f"{s['out']}: {s['sequences']} sequences, {s['frames']} frames, {s['scenes']} scenes. "
          f"Check it with: scemos check-data {s['out']}")
    return 0
