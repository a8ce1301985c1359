"""`scemos import-trumans SRC --out DST`: convert a TRUMANS release (docs/trumans.md)."""

from __future__ import annotations

import sys

from scemos_jax.errors import ScemosError

NAME = "import-trumans"
HELP = "import a TRUMANS release folder into the project's dataset format (resumable)"


def add_arguments(parser) -> None:
    parser.add_argument("src", metavar="SRC", help="the TRUMANS folder (seg_name.npy, Scene_mesh/, Actions/, ...)")
    parser.add_argument("--out", required=True, metavar="DST", help="dataset folder to create")
    parser.add_argument("--fps", type=float, default=30.0, help="capture rate of the release in frames/s (default 30)")
    parser.add_argument("--smplx-model", metavar="PATH", default=None,
                        help="SMPL-X .npz or a folder with SMPLX_<GENDER>.npz; needed when human_joints.npy is absent")
    parser.add_argument("--gender", default="neutral", choices=("neutral", "male", "female"),
                        help="which SMPL-X model file to use in a --smplx-model folder (default neutral)")
    parser.add_argument("--betas", type=float, nargs="+", default=None, metavar="B",
                        help="body shape (up to 10 values) for the SMPL-X path; zeros by default")
    parser.add_argument("--use-smplx", action="store_true", help="pose SMPL-X even when human_joints.npy exists")
    parser.add_argument("--min-frames", type=int, default=30,
                        help="drop pieces shorter than this after cutting at bad frames (default 30)")
    parser.add_argument("--pose-tolerance", type=float, nargs=2, default=(0.02, 2.0), metavar=("M", "DEG"),
                        help="first-frame object poses this close share a scene (default 0.02 m, 2 degrees)")
    parser.add_argument("--overwrite", action="store_true", help="replace DST if it exists (only once complete)")


def run(args) -> int:
    from scemos_jax.data.importers.trumans import TrumansOptions, import_trumans

    if args.min_frames < 1:
        raise ScemosError(f"--min-frames must be at least 1, got {args.min_frames}")
    options = TrumansOptions(fps=args.fps, smplx_model=args.smplx_model, gender=args.gender,
                             betas=tuple(args.betas) if args.betas else None, use_smplx=args.use_smplx,
                             min_frames=args.min_frames, pose_tolerance_m=args.pose_tolerance[0],
                             pose_tolerance_deg=args.pose_tolerance[1], overwrite=args.overwrite,
                             progress=sys.stderr.isatty())
    s = import_trumans(args.src, args.out, options)
    print(f"{s['out']}: {s['sequences']} sequences, {s['frames']} frames at {s['fps']:g} fps "
          f"({s['frames'] / s['fps'] / 3600:.2f} h), {s['scenes']} scenes in {s['rooms']} rooms; "
          f"joints from {s['joints_source']}. Check it with: scemos check-data {s['out']}")
    return 0
