"""`scemos bev DATA SCENE_ID --start X,Z --yaw DEG --out bev.png [--view overhead]`: render one BEV image to look at."""

from __future__ import annotations

import math

from scemos_jax.errors import ScemosError
from scemos_jax.io_utils import atomic_path

NAME = "bev"
HELP = "render a scene's bird's-eye view with the start marked (a PNG)"


def parse_start(text: str) -> tuple[float, float]:
    """'X,Z' in metres -> (x, z)."""
    try:
        x, z = (float(p) for p in text.split(","))
    except ValueError:
        raise ScemosError(f"--start must be X,Z in metres (e.g. 1.5,-0.3), got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(z)):
        raise ScemosError(f"--start must be finite, got {text!r}")
    return x, z


def add_arguments(parser) -> None:
    parser.add_argument("data", help="dataset folder")
    parser.add_argument("scene_id", help="scene id in the dataset")
    parser.add_argument("--start", required=True, help="root start X,Z in metres")
    parser.add_argument("--yaw", type=float, default=0.0, help="start heading in degrees (0 faces +z)")
    parser.add_argument("--out", required=True, help="output PNG")
    parser.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    parser.add_argument("--size", type=int, default=224, help="image side in pixels")
    parser.add_argument("--spp", type=int, default=4, help="samples per pixel")
    parser.add_argument("--ceiling-cut", type=float, default=2.0, help="geometry above this y (m) is removed")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--variant", default=None, help="Mitsuba variant of the corner view (default: best that works here)")
    parser.add_argument("--view", default="corner",
                        help="corner (default): the paper's elevated Mitsuba view; overhead: start-centred, heading-up (Embree)")
    parser.add_argument("--extent", type=float, default=None,
                        help="overhead view: the image's side in metres (default 8)")


def run(args) -> int:
    import imageio.v3 as iio

    from scemos_jax.folder_safety import refuse_existing_file

    from scemos_jax.dataset import open_dataset
    from scemos_jax.scene.bev import render_bev

    start = parse_start(args.start)
    if not args.out.lower().endswith(".png"):
        raise ScemosError(f"--out must be a .png file, got {args.out!r}")
    refuse_existing_file(args.out, args.overwrite)
    scene = open_dataset(args.data).scene(args.scene_id)
    image = render_bev(scene, start, math.radians(args.yaw), size=args.size, ceiling_cut=args.ceiling_cut,
                       spp=args.spp, seed=args.seed, variant=args.variant, view=args.view, extent=args.extent)
    with atomic_path(args.out) as tmp:
        iio.imwrite(tmp, image, extension=".png")
    print(f"wrote {args.out} ({args.size}x{args.size})")
    return 0
