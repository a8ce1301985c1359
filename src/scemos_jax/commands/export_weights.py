"""`scemos export-weights --workdir W --out DIR`: a pipeline workdir's trained models as a small
folder (safetensors + configs + stats + a SHA-256 manifest) that `scemos generate` and `scemos
evaluate` read with `--weights DIR`."""

from __future__ import annotations

import os
import shlex

NAME = "export-weights"
HELP = "export the trained models of a pipeline workdir (safetensors, configs, stats, manifest) for --weights"


def add_arguments(parser) -> None:
    from scemos_jax.generate.weights import DTYPES, MAX_MB

    parser.add_argument("--workdir", required=True, help="a pipeline workdir (scemos pipeline)")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="folder to write (new or empty, or an earlier export with --overwrite)")
    parser.add_argument("--checkpoint", choices=("latest", "best"), default="latest",
                        help="each model's newest checkpoint, or its best by validation loss")
    parser.add_argument("--dtype", choices=DTYPES, default="float16",
                        help="storage type of the floating weights (default float16; read back as float32)")
    a1 = parser.add_mutually_exclusive_group()
    a1.add_argument("--a1", action="store_true", help="also export the A1 baseline (W/baselines/a1)")
    a1.add_argument("--a1-from", metavar="EXPORT",
                    help="carry the A1 baseline over from an earlier export (a folder or a shipped release "
                         "name), checked against its manifest, instead of training it again")
    parser.add_argument("--max-mb", type=float, default=MAX_MB,
                        help=f"refuse an export larger than this in all (default {MAX_MB:g} MB)")
    parser.add_argument("--overwrite", action="store_true", help="replace an earlier export in DIR")


def _check_out(out: str, workdir: str, overwrite: bool) -> dict | None:
    """The manifest of the export DIR holds (to replace with --overwrite), or None for a new or empty DIR."""
    from scemos_jax import folder_safety
    from scemos_jax.errors import ScemosError
    from scemos_jax.generate.weights import MANIFEST, is_export

    if os.path.exists(out) and not os.path.isdir(out):
        raise ScemosError(f"--out {out}: is a file; --out names the folder the weights go to")
    folder_safety.check_apart(out, {"--workdir": workdir})
    if not os.path.isdir(out) or not os.listdir(out):
        return None
    if not is_export(out):
        raise folder_safety.UnsafeOutput(f"--out {out}: is not an export of weights that scemos wrote (no {MANIFEST}) "
                                         f"and is not empty; {folder_safety.PICK_ANOTHER}")
    if not overwrite:
        raise ScemosError(f"--out {out}: already holds exported weights; pass --overwrite to replace them")
    return folder_safety.read_json_object(os.path.join(out, MANIFEST))


def run(args) -> int:
    from scemos_jax import folder_safety
    from scemos_jax.errors import ScemosError
    from scemos_jax.generate import weights
    from scemos_jax.io_utils import check_writable

    if not args.max_mb > 0:
        raise ScemosError(f"--max-mb must be positive, got {args.max_mb}")
    previous = _check_out(args.out, args.workdir, args.overwrite)
    check_writable(args.out)  # before reading every model
    # read into memory before anything is written, so --a1-from may name the export being replaced
    a1_from = weights.Export(weights.resolve(args.a1_from)) if args.a1_from else None
    files = weights.export_payload(args.workdir, which=args.checkpoint, dtype=args.dtype, with_a1=args.a1,
                                   a1_from=a1_from)
    total = sum(len(d) for d in files.values())
    if total > args.max_mb * 1e6:
        raise ScemosError(f"--out {args.out}: the export would be {total / 1e6:.1f} MB, above --max-mb "
                          f"{args.max_mb:g}; nothing written (a smaller --dtype, or a larger --max-mb)")
    command = ["scemos", NAME, "--workdir", args.workdir, "--out", args.out, "--checkpoint", args.checkpoint,
               "--dtype", args.dtype] + (["--a1"] if args.a1 else []) \
        + (["--a1-from", str(a1_from.folder)] if a1_from is not None else [])
    info = weights.manifest(files, workdir=args.workdir, which=args.checkpoint, dtype=args.dtype,
                            command=" ".join(shlex.quote(str(a)) for a in command), a1_from=a1_from)
    os.makedirs(args.out, exist_ok=True)
    with folder_safety.folder_lock(args.out):
        weights.write_export(args.out, files, info, previous)
    for rel, entry in info["files"].items():
        print(f"{entry['bytes'] / 1e6:9.3f} MB  {rel}")
    print(f"weights written to {args.out}: {total / 1e6:.2f} MB in all ({args.dtype}, {args.checkpoint} checkpoints)")
    return 0
