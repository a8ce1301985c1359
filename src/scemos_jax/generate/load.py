"""Load the three trained models of one pipeline workdir for generation.

Layout read (the pipeline writes it; each subfolder is a `scemos train` workdir with `config.json`
and orbax checkpoints under `checkpoints/<step>`):

    W/tokenizer/   the motion tokenizer     (config.task == "tokenizer")
    W/planner/     the motion planner       (config.task == "planner")
    W/refiner/     the trajectory refiner   (config.task == "refiner"; optional, see `require_refiner`)
    W/stats.npz    normalisation statistics of the training split (motion.save_stats)

Only the newest checkpoint that reads back intact (its SHA-256 digest matches) is used
(train.checkpoint.restore_model); every problem is a DataError naming the file. `load_exported`
builds the same Models from a folder `scemos export-weights` wrote (generate/weights.py).
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import Any

import numpy as np

from scemos_jax.errors import DataError, ScemosError
from scemos_jax.motion.normalize import NormStats, load_stats
from scemos_jax.workdir import PLANNER, REFINER, STATS, TOKENIZER


@dataclasses.dataclass
class Models:
    """Everything generation needs. Variables are plain pytrees; the encoders are host objects.

    tokenizer, tokenizer_vars: the motion tokenizer and its {"params", "codebook"}; planner_params,
    refiner_params: param trees (refiner may be None: no refinement). text_encoder: `.encode(texts, max_length) -> (B, L, D), (B, L)`;
    image_encoder: `.encode(uint8 (B, S, S, 3)) -> (B, 49, D)` when the planner takes features, None
    when it has its own BEV CNN. fps: model frame rate; grid, radius, ceiling_cut: height maps;
    window_tokens: decoder window; context_tokens: planner context length; bev_every: tokens
    between BEV re-captures; bev_view, bev_extent: the BEV the planner was trained on ("corner" |
    "overhead", the overhead side in metres); sampling: the planner config's defaults; code_motion:
    (K, 3) each code's mean root motion over a token for goal steering (generate/steering.py), or
    None where the tokenizer's tokens are not at hand; workdir or weights: where they were read.
    """

    tokenizer: Any
    tokenizer_vars: Any
    planner: Any
    planner_params: Any
    refiner: Any
    refiner_params: Any
    stats: NormStats
    text_encoder: Any
    image_encoder: Any = None
    fps: float = 10.0
    grid: int = 32
    radius: float = 0.6
    ceiling_cut: float = 2.0
    text_len: int = 32
    bev_size: int = 224
    bev_view: str = "corner"
    bev_extent: float = 8.0  # scene.overhead.DEFAULT_EXTENT
    window_tokens: int = 20
    context_tokens: int = 19
    bev_every: int = 20
    sampling: dict = dataclasses.field(default_factory=lambda: {"guidance_scale": 1.0, "temperature": 1.0,
                                                                  "top_k": 0})
    encoders: dict = dataclasses.field(default_factory=dict)
    code_motion: Any = None
    workdir: str = ""  # the pipeline workdir read, or "" for exported weights
    weights: str = ""  # the exported folder read (load_exported), or ""
    # compiled loops and refiner (generate/api.py), owned here so they live and die with these models
    compiled: dict = dataclasses.field(default_factory=dict, repr=False, compare=False)

    @property
    def codebook_size(self) -> int:
        return int(self.planner.codebook_size)


def _text_encoder(config):
    from scemos_jax.encoders.text import load_text_encoder

    path = str(config.encoders.get("text_checkpoint", "") or "") or None
    return load_text_encoder(str(config.encoders.text), path)


def _image_encoder(config):
    from scemos_jax.encoders.image import load_image_encoder

    path = str(config.encoders.get("bev_checkpoint", "") or "")
    if not path:
        raise DataError("planner config: encoders.bev = 'dinov2' needs encoders.bev_checkpoint (a folder)")
    return load_image_encoder(path)


def load_models(workdir: str | pathlib.Path, *, require_refiner: bool = True, text_encoder: Any = None,
                which: str = "latest") -> Models:
    """The models of pipeline workdir W (layout above). `text_encoder` replaces the config's one;
    `which="best"` loads each model's best checkpoint by validation loss instead of its newest."""
    from scemos_jax.train.checkpoint import restore_model

    root = pathlib.Path(workdir).resolve()
    if not root.is_dir():
        raise DataError(f"{root}: workdir not found")
    wanted = [TOKENIZER, PLANNER] + ([REFINER] if require_refiner else [])
    missing = [str(root / n) for n in wanted if not (root / n).is_dir()] + \
        ([str(root / STATS)] if not (root / STATS).is_file() else [])
    if missing:
        raise DataError(f"{root}: not a complete pipeline workdir; missing {', '.join(missing)} "
                        "(run `scemos pipeline` first)")
    vq_cfg, vq_vars = restore_model(root / TOKENIZER, expected_task=TOKENIZER, which=which)
    pl_cfg, pl_vars = restore_model(root / PLANNER, expected_task=PLANNER, which=which)
    refiner = None
    if (root / REFINER).is_dir():
        refiner = restore_model(root / REFINER, expected_task=REFINER, which=which)
    stats = load_stats(root / STATS)
    return _assemble(root, (vq_cfg, vq_vars), (pl_cfg, pl_vars), refiner, stats, text_encoder, workdir=str(root),
                     code_motion=workdir_code_motion(root / TOKENIZER, which, stats, vq_cfg))


def load_exported(folder: str | pathlib.Path, *, part: str = "", require_refiner: bool = True,
                  text_encoder: Any = None) -> Models:
    """The same Models from a folder `scemos export-weights` wrote (generate/weights.py), each file's
    SHA-256 checked against its weights.json; `part="a1"` reads the A1 baseline's models."""
    from scemos_jax.generate.weights import Export

    export = Export(folder)
    prefix = f"{part}/" if part else ""
    if require_refiner and not export.has(f"{prefix}{REFINER}.json"):
        raise DataError(f"{export.folder}: the export holds no {prefix}{REFINER}")
    infos = {name: export.model(prefix + name) for name in (TOKENIZER, PLANNER, REFINER)
             if export.has(f"{prefix}{name}.json")}
    read = {name: info[1:] for name, info in infos.items()}
    missing = [f"{prefix}{n}" for n in (TOKENIZER, PLANNER) if n not in read]
    if missing:
        raise DataError(f"{export.folder}: the export holds no {', '.join(missing)}")
    table = infos[TOKENIZER][0].get("code_motion")  # exports made before goal steering have none
    return _assemble(export.folder / part, read[TOKENIZER], read[PLANNER], read.get(REFINER), export.stats(part),
                     text_encoder, weights=str(export.folder),
                     code_motion=None if table is None else np.asarray(table, np.float32))


def workdir_code_motion(tokenizer_dir: pathlib.Path, which: str, stats: NormStats, config) -> np.ndarray | None:
    """(K, 3) goal-steering table (steering.code_motion) from the train split of the tokens of the
    tokenizer workdir's `which` checkpoint, or None when they were not written (no tokenize stage)."""
    from scemos_jax.features.token_store import TokenStore
    from scemos_jax.generate.steering import code_motion
    from scemos_jax.train.tokens import tokens_dir

    directory = pathlib.Path(tokens_dir(str(tokenizer_dir), which=which))
    if not (directory / "meta.json").is_file():
        return None
    store = TokenStore(str(directory))
    fpt = int(config.data.frames_per_token)
    codes, root = [], []
    for s in store.meta["sequences"]:
        if s["split"] == "train":  # only the root channels (3 of 263) are read off the memory map
            codes.append(store.sequence_codes(s["id"]))
            root.append(np.asarray(store.recon[s["frame_offset"]:s["frame_offset"] + fpt * s["num_tokens"], :3]))
    if not codes:
        return None
    std, mean = (np.asarray(v, np.float64)[:3] for v in (stats.std, stats.mean))
    si = np.concatenate(root).astype(np.float64) * std + mean
    return code_motion(np.concatenate(codes), si.reshape(-1, fpt, 3), float(config.data.fps), store.codebook_size)


def _assemble(root: pathlib.Path, tokenizer, planner, refiner, stats: NormStats, text_encoder: Any,
              workdir: str = "", weights: str = "", code_motion: np.ndarray | None = None) -> Models:
    """Models from (config, variables) of the tokenizer, the planner and the refiner (or None); `root`
    names errors."""
    from scemos_jax.models.registry import build_model

    (vq_cfg, vq_vars), (pl_cfg, pl_vars) = tokenizer, planner
    refiner_model = refiner_params = None
    if refiner is not None:
        refiner_model, refiner_params = build_model("refiner", refiner[0]), refiner[1]["params"]
    vq = build_model("tokenizer", vq_cfg)
    planner = build_model("planner", pl_cfg)
    if int(planner.codebook_size) != int(vq.codebook_size):
        raise DataError(f"{root}: planner codebook_size {planner.codebook_size} != tokenizer's {vq.codebook_size}")
    if not vq.causal:
        raise DataError(f"{root / TOKENIZER}: generation needs a causal decoder (model.causal = true)")
    if vq_cfg.scene.repr == "voxel":
        raise ScemosError(f"{root / TOKENIZER}: scene.repr 'voxel' is not supported by generation (height maps only)")
    data = pl_cfg.data
    window = int(data.tokens_per_window)
    seq = int(data.get("sequence_tokens", 2 * window))
    sampling = pl_cfg.get("sampling")
    return Models(
        tokenizer=vq, tokenizer_vars=vq_vars, planner=planner, planner_params=pl_vars["params"],
        refiner=refiner_model, refiner_params=refiner_params, stats=stats,
        text_encoder=text_encoder if text_encoder is not None else _text_encoder(pl_cfg),
        image_encoder=None if planner.bev_encoder == "cnn" else _image_encoder(pl_cfg),
        fps=float(vq_cfg.data.fps), grid=int(vq_cfg.scene.grid), radius=float(vq_cfg.scene.radius),
        ceiling_cut=float(vq_cfg.scene.ceiling_cut), text_len=int(data.get("text_len", 32)),
        bev_size=int(data.bev_size), window_tokens=window, context_tokens=max(seq - 1 - window, 0),
        bev_every=int(data.get("bev_stride", window)), **bev_view_fields(pl_cfg),
        sampling=dict(sampling.to_dict()) if sampling is not None else {"guidance_scale": 1.0, "temperature": 1.0,
                                                                         "top_k": 0},
        encoders={"text": str(pl_cfg.encoders.text), "bev": str(pl_cfg.encoders.bev)}, code_motion=code_motion,
        workdir=workdir, weights=weights)


def bev_view_fields(config) -> dict:
    """Models' bev_view / bev_extent fields from a planner config (cache.bev_view reads and checks them)."""
    from scemos_jax.features import cache

    view = cache.bev_view(config)
    return {"bev_view": view["view"], **({"bev_extent": view["extent"]} if "extent" in view else {})}


def models_summary(models: Models) -> str:
    """One JSON line describing the loaded models (for logs and outputs)."""
    return json.dumps({"workdir": models.workdir, "weights": models.weights, "fps": models.fps, "grid": models.grid,
                       "codebook_size": models.codebook_size, "refiner": models.refiner is not None,
                       "encoders": models.encoders}, sort_keys=True)
