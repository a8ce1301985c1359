"""`scemos import-trumans SRC --out DST`: convert a TRUMANS release (docs/trumans.md)."""

from __future__ import annotations

import sys

from scemos_jax.errors import ScemosError

NAME = "import-trumans"
HELP = "import a TRUMANS release folder into the project's dataset format (resumable)"


def add_arguments(parser) -> None:
    parser.add_argument("src", metavar="SRC", help="the TRUMANS folder (seg_name.npy, Scene_mesh/, Actions/, ...)")
    parser.add_argument("--out", metavar="DST", help="dataset folder to create (not with --check)")
    parser.add_argument("--fps", type=float, default=30.0, help="capture rate of the release in frames/s (default 30)")
    parser.add_argument("--smplx-model", metavar="PATH", default=None,
                        help="SMPL-X .npz or a folder with SMPLX_<GENDER>.npz; needed when human_joints.npy is absent, "
                             "and with both joint sources the report gives the SMPL-X fit to human_joints")
    parser.add_argument("--gender", default="male", choices=("neutral", "male", "female"),
                        help="which SMPL-X model file to use in a --smplx-model folder (default male, as the authors fit)")
    parser.add_argument("--betas", type=float, nargs="+", default=None, metavar="B",
                        help="body shape (up to 10 values) for the SMPL-X path; betas.npy, else zeros, by default")
    parser.add_argument("--use-smplx", action="store_true", help="pose SMPL-X even when human_joints.npy exists")
    parser.add_argument("--min-frames", type=int, default=30,
                        help="drop pieces shorter than this after cutting at bad frames (default 30)")
    parser.add_argument("--pose-tolerance", type=float, nargs=2, default=(0.02, 2.0), metavar=("M", "DEG"),
                        help="first-frame object poses this close share a scene (default 0.02 m, 2 degrees)")
    parser.add_argument("--augmented", action="store_true",
                        help="import the <segment>_augment<k> clips too (the base recording's actions, objects from object_mat)")
    parser.add_argument("--split", default="released", choices=("released", "70-10-20"),
                        help="room split: 'released' (first int(0.7 S) train, rest test; default) or 70/10/20")
    parser.add_argument("--frame-index", default=None, choices=("frame_id", "row"),
                        help="how Actions/ and Object_pose/ frames are counted; required when a frame_id is not 0..n-1")
    parser.add_argument("--check", action="store_true", help="only check the release and print the import report")
    parser.add_argument("--preview", metavar="DIR", default=None,
                        help="write a top-view PNG per segment (scene, pelvis path, objects under a sitting pelvis) to DIR")
    parser.add_argument("--preview-count", type=int, default=4, metavar="N", help="segments to preview (default 4)")
    parser.add_argument("--overwrite", action="store_true", help="replace DST if it exists (only once complete)")


def run(args) -> int:
    from scemos_jax.sources.importers.trumans import TrumansOptions, check_trumans, import_trumans

    if args.min_frames < 1:
        raise ScemosError(f"--min-frames must be at least 1, got {args.min_frames}")
    if (args.out is None) != args.check:
        raise ScemosError("pass --out DST to import, or --check to only check the release")
    options = TrumansOptions(fps=args.fps, smplx_model=args.smplx_model, gender=args.gender,
                             betas=tuple(args.betas) if args.betas else None, use_smplx=args.use_smplx,
                             min_frames=args.min_frames, pose_tolerance_m=args.pose_tolerance[0],
                             pose_tolerance_deg=args.pose_tolerance[1], augmented=args.augmented, split=args.split,
                             frame_index=args.frame_index, overwrite=args.overwrite, progress=sys.stderr.isatty())
    if args.check or args.preview:
        c = check_trumans(args.src, options)
        _print_report(c["report"])
        if args.preview:
            from scemos_jax.sources.importers.trumans_preview import write_previews

            for line in write_previews(c["checked"], args.preview, args.preview_count, options.fps):
                print(line)
        if args.check:
            print(f"{c['src']}: {c['segments']} segments to import, {c['frames']} frames after cutting")
            return 0
    s = import_trumans(args.src, args.out, options)
    _print_report(s["report"])
    print(f"{s['out']}: {s['sequences']} sequences, {s['frames']} frames at {s['fps']:g} fps "
          f"({s['frames'] / s['fps'] / 3600:.2f} h), {s['scenes']} scenes in {s['rooms']} rooms; "
          f"joints from {s['joints_source']}. Check it with: scemos check-data {s['out']}")
    return 0


def _print_report(lines) -> None:
    for line in lines:
        print(f"scemos import-trumans: {line}", file=sys.stderr)
