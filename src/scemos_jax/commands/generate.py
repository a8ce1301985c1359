"""`scemos generate --workdir W --text T [--text T2 ...] --out DIR`: motions in a scene from text
(or `--weights DIR|NAME --data DATA` for exported weights, without a workdir)."""

from __future__ import annotations

import json
import math
import os
import sys

from scemos_jax.errors import ScemosError
from scemos_jax.io_utils import check_writable

NAME = "generate"
HELP = "generate a scene-aware motion from text (writes .npz, .bvh and .mp4)"
MAX_OUT_FPS = 1000.0  # beyond this the resampled outputs only fill memory and disk


def _point(text: str | None, flag: str = "--start"):
    """World (x, z) metres from "X,Z", or None."""
    if text is None:
        return None
    try:
        x, z = (float(v) for v in text.split(","))
    except ValueError:
        raise ScemosError(f"{flag} must look like X,Z (metres), got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(z)):
        raise ScemosError(f"{flag} must be finite, got {text!r}")
    return [x, z]


def add_arguments(parser) -> None:
    models = parser.add_mutually_exclusive_group(required=True)
    models.add_argument("--workdir", help="pipeline workdir (tokenizer/, planner/, refiner/, stats.npz)")
    models.add_argument("--weights", metavar="DIR|NAME",
                        help="exported weights (scemos export-weights), or the name of a shipped release")
    parser.add_argument("--data", default=None,
                        help="dataset folder (default with --workdir: the planner config's data.root)")
    parser.add_argument("--checkpoint", choices=("latest", "best"), default="latest",
                        help="each model's newest checkpoint, or its best by validation loss (kept when trained "
                             "with eval_every; the planner should then have trained on the best tokenizer's tokens)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--scene", default=None, metavar="ID", help="scene id (default: the first test scene)")
    where.add_argument("--scene-mesh", default=None, metavar="PATH", help="your own room: an OBJ, PLY or GLB file")
    parser.add_argument("--text", action="append", required=True, help="instruction; repeat to chain instructions")
    parser.add_argument("--start", default=None, metavar="X,Z", help="start root position in metres (default: a free spot)")
    parser.add_argument("--yaw", type=float, default=None, metavar="DEG", help="start heading in degrees (0 faces +z)")
    parser.add_argument("--frames", type=int, default=80, help="frame budget at the model rate (default 80)")
    parser.add_argument("--out-fps", type=float, default=30.0, help="frame rate of the outputs (default 30)")
    parser.add_argument("--cfg-scale", type=float, default=None, help="guidance scale (default: the planner config's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--temperature", type=float, default=None, help="sampling temperature (0: greedy)")
    parser.add_argument("--top-k", type=int, default=None, help="sample among the k most likely tokens (0: all)")
    parser.add_argument("--bev-every", type=int, default=None, help="tokens between BEV re-captures (default: a window)")
    parser.add_argument("--goal", default=None, metavar="X,Z",
                        help="where to go, world metres, for a planner with a goal input (default: its goal head's "
                             "estimate from the BEV and the text)")
    parser.add_argument("--steer", type=float, default=None, metavar="S",
                        help="goal steering's strength: 0 lets the planner alone choose every token (default: 5 for "
                             "a planner with a goal input whose models carry the code motion table, else 0; "
                             "docs/generation.md)")
    parser.add_argument("--no-settle", action="store_true",
                        help="let the planner alone end an instruction (default: it ends once the body sits or lies "
                             "still on the seat or bed it was led to; docs/generation.md)")
    parser.add_argument("--no-project", action="store_true",
                        help="keep the decoded body where it is (default: each frame's body is moved out of the "
                             "solids it is in, by at most 0.5 m; docs/generation.md)")
    parser.add_argument("--candidates", type=int, default=1, metavar="N",
                        help="generate the motion N times in one batch and keep the one that ends seated or lying "
                             "on the seat or bed at its goal, else nearest the goal (default 1; needs a goal-input "
                             "planner; docs/generation.md)")
    parser.add_argument("--no-video", action="store_true", help="skip the MP4")
    parser.add_argument("--strip", action="store_true", help="also a PNG of four frames, first to last")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")


def _scene(args, models):
    """(scene object, id) from --scene-mesh, or the dataset (--data or the planner's data.root)."""
    if args.scene_mesh:
        from scemos_jax.scene.mesh_io import load_mesh

        return load_mesh(args.scene_mesh), os.path.splitext(os.path.basename(args.scene_mesh))[0]
    from scemos_jax import configs
    from scemos_jax.dataset.reader import open_dataset

    root = _data_root(args, models)
    if not root:
        raise ScemosError("no dataset: pass --data DATA, or --scene-mesh PATH for your own room")
    ds = open_dataset(root)
    scene_id = args.scene
    if scene_id is None:
        test = ds.scene_ids("test")
        if not test:
            raise ScemosError(f"{root}: the test split has no scenes; pass --scene ID")
        scene_id = test[0]
    elif scene_id not in ds.scene_ids():
        raise ScemosError(f"{root}: no scene {scene_id!r} (scenes: {', '.join(ds.scene_ids()[:10])} ...)")
    return ds.scene(scene_id), scene_id


def _data_root(args, models) -> str:
    """--data, else the dataset the workdir's planner trained on ("" for exported weights)."""
    from scemos_jax import configs

    if args.data or not models.workdir:
        return args.data or ""
    return str(configs.config_from_workdir(os.path.join(models.workdir, "planner")).data.get("root", ""))


def is_generated_npz(path: str) -> bool:
    """An .npz that `scemos generate` wrote (generate/outputs.py's keys)."""
    import zipfile

    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
    except (OSError, zipfile.BadZipFile):
        return False
    return {"joints.npy", "texts.npy", "seed.npy", "spans.npy", "bvh_fit_error_mm.npy"} <= names


def _check_out(args, models, scene_id: str) -> None:
    """--out is a folder outside the workdir and the dataset, and the files this run writes there
    replace only an earlier generation's outputs, never a file of the user's."""
    from scemos_jax import folder_safety

    out = args.out
    if os.path.exists(out) and not os.path.isdir(out):
        raise ScemosError(f"--out {out}: is a file; --out names the folder the .npz, .bvh and .mp4 go to")
    data = None if args.scene_mesh else _data_root(args, models)
    folder_safety.check_apart(out, {"--workdir": args.workdir and models.workdir,
                                    "--weights": args.weights and models.weights, "the dataset": data},
                              allow_contains=True)
    prefix = os.path.join(out, f"{scene_id}_seed{args.seed}")
    targets = ([prefix + ".npz", prefix + ".bvh"] + ([] if args.no_video else [prefix + ".mp4"])
               + ([prefix + ".png"] if args.strip else []))
    folder_safety.refuse_overwrite(targets, ours=is_generated_npz(prefix + ".npz"), what="a generated motion",
                                   where=out)


def run(args) -> int:
    from scemos_jax.generate import generate, load_exported, load_models
    from scemos_jax.generate.weights import resolve
    from scemos_jax.generate.outputs import write_outputs

    if args.frames < 1:
        raise ScemosError(f"--frames must be positive, got {args.frames}")
    if not 0 < args.out_fps <= MAX_OUT_FPS:
        raise ScemosError(f"--out-fps must be a number in (0, {MAX_OUT_FPS:g}], got {args.out_fps}")
    if any(not t.strip() for t in args.text):
        raise ScemosError("--text must not be empty")
    if args.weights and args.checkpoint != "latest":
        raise ScemosError("--checkpoint applies to --workdir; exported weights hold the checkpoint they were "
                          "exported from (scemos export-weights --checkpoint)")
    models = load_exported(resolve(args.weights)) if args.weights else load_models(args.workdir, which=args.checkpoint)
    scene, scene_id = _scene(args, models)
    _check_out(args, models, scene_id)  # before the generation, not after it
    check_writable(args.out)  # not after the whole generation
    start = _point(args.start)
    goal = _point(args.goal, "--goal")
    if start is not None:  # a body must fit there: not outside the room, in a wall or in the sofa
        from scemos_jax.generate.start import place_start

        start, moved = place_start(scene, start, ceiling_cut=models.ceiling_cut)
        if moved:
            print(f"scemos generate: {moved}", file=sys.stderr, flush=True)
    yaw = None if args.yaw is None else math.radians(args.yaw)
    [motion] = generate(models, [scene], [args.text], None if start is None else [start],
                        None if yaw is None else [yaw], frames=args.frames, cfg_scale=args.cfg_scale, seed=args.seed,
                        temperature=args.temperature, top_k=args.top_k, bev_every=args.bev_every,
                        goal_targets=None if goal is None else [goal], steer=args.steer,
                        settle=not args.no_settle, project=not args.no_project, candidates=args.candidates,
                        progress=True)
    motion.scene_id = scene_id
    name = f"{scene_id}_seed{args.seed}"
    written = write_outputs(motion, args.out, name, out_fps=args.out_fps, scene=scene, video=not args.no_video,
                            strip=args.strip)
    print(json.dumps({"scene": scene_id, "texts": motion.texts, "frames": written["frames"], "fps": args.out_fps,
                      "npz": written["npz"], "bvh": written["bvh"], "mp4": written["mp4"], "png": written["png"],
                      "bvh_fit_error_mm": written["bvh_fit_error_mm"],
                      "candidate": motion.candidate, "candidate_scores": None if motion.candidate_scores is None
                      else [round(float(v), 3) for v in motion.candidate_scores],
                      "timing_s": {k: round(v, 4) for k, v in motion.timing.items()}}, sort_keys=True))
    return 0
