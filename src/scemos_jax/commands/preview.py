"""`scemos preview DIR --sequence ID --out FILE.mp4|.gif`: render a sequence moving in its scene."""

from __future__ import annotations

import sys

from scemos_jax.dataset.reader import open_dataset
from scemos_jax.errors import ScemosError

NAME = "preview"
HELP = "render a dataset sequence in its scene as an MP4 or GIF (top view + 3/4 view)"


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ScemosError(f"--size must look like 1280x640, got {text!r}") from None
    if w < 64 or h < 32:
        raise ScemosError(f"--size {text} is too small (at least 64x32)")
    return w, h


def add_arguments(parser) -> None:
    parser.add_argument("data", metavar="DIR", help="dataset folder")
    parser.add_argument("--sequence", required=True, metavar="ID", help="sequence id (see motions/sequences.json)")
    parser.add_argument("--out", required=True, metavar="FILE", help="output video: .mp4 or .gif")
    parser.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    parser.add_argument("--fps", type=float, default=30.0, help="output frame rate (default 30)")
    parser.add_argument("--max-seconds", type=float, default=None, help="render at most this many seconds")
    parser.add_argument("--size", default="1280x640", help="video size WxH in pixels (rounded to multiples of 16)")


def run(args) -> int:
    from scemos_jax.folder_safety import refuse_existing_file
    from scemos_jax.viz.preview import render_sequence_preview

    if not args.out.lower().endswith((".mp4", ".gif")):
        raise ScemosError(f"--out {args.out}: the file must end in .mp4 or .gif")
    refuse_existing_file(args.out, args.overwrite)
    if not args.fps > 0:
        raise ScemosError(f"--fps must be positive, got {args.fps}")
    if args.max_seconds is not None and not args.max_seconds > 0:
        raise ScemosError(f"--max-seconds must be positive, got {args.max_seconds}")
    ds = open_dataset(args.data)
    result = render_sequence_preview(ds, args.sequence, args.out, out_fps=args.fps, max_seconds=args.max_seconds,
                                     size=_size(args.size), progress=True)
    print(f"wrote {result['path']} ({result['frames']} frames at {result['fps']:g} fps, "
          f"{result['size'][0]}x{result['size'][1]})")
    return 0
