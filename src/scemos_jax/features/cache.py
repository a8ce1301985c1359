"""The feature cache beside a dataset: where each part lives, what keys it, and how to read it.

Layout (docs/pipeline.md): `<cache root>/<part>-<key>/` for part in motion, heightmap, text, bev,
bevfeat, with `<cache root>` = `config.data.cache_dir` or `DATA/cache`. `key` is the first 16 hex
digits of a SHA-256 over the JSON of everything that produced the part (`part_inputs`); a part is
complete when its `meta.json` (those inputs, written last) exists, so a change of any input gives
a new folder and never serves stale data.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shlex
from typing import Any

import numpy as np

from scemos_jax.errors import DataError, ScemosError
from scemos_jax.io_utils import load_npy
from scemos_jax.motion import layout
from scemos_jax.motion.normalize import NormStats, load_stats

META = "meta.json"
PARTS = ("motion", "heightmap", "text", "bev", "bevfeat")
DEFAULT_BEV_CAPTURE_STRIDE = 10  # capture frames between BEV renders
DEFAULT_TEXT_LEN = 32
DEFAULT_BEV_SPP = 4
BEV_SEED = 0


# ---------------------------------------------------------------------------------- identity


def _file_digest(path: str, h) -> None:
    with open(path, "rb") as f:
        for block in iter(functools.partial(f.read, 1 << 22), b""):
            h.update(block)


@functools.lru_cache(maxsize=16)
def _identity_of(root: str, stamp: tuple) -> str:
    h = hashlib.sha256()
    for rel, _, _ in stamp:
        h.update(rel.encode() + b"\0")
        _file_digest(os.path.join(root, rel), h)
    return h.hexdigest()[:16]


def dataset_files(root: str) -> list[str]:
    """Relative paths of the files that define a dataset's content (indexes, joints, scenes)."""
    rels = ["dataset.json", os.path.join("motions", "sequences.json"), os.path.join("motions", "joints.npy")]
    scenes = os.path.join(root, "scenes")
    if os.path.isdir(scenes):
        for sid in sorted(os.listdir(scenes)):
            for name in ("scene.json", "mesh.npz"):
                if os.path.isfile(os.path.join(scenes, sid, name)):
                    rels.append(os.path.join("scenes", sid, name))
    return [r for r in rels if os.path.isfile(os.path.join(root, r))]


def dataset_identity(root: str) -> str:
    """SHA-256 (16 hex) of the dataset's content; memoised per file sizes and modification times."""
    root = os.path.abspath(root)
    if not os.path.isfile(os.path.join(root, "dataset.json")):
        raise DataError(f"{root}: not a dataset (dataset.json is missing)")
    stamp = tuple((r, os.stat(os.path.join(root, r)).st_size, os.stat(os.path.join(root, r)).st_mtime_ns)
                  for r in dataset_files(root))
    return _identity_of(root, stamp)


# ------------------------------------------------------------------------------------- keys


def _get(block, name: str, default):
    value = block.get(name, default) if block is not None else default
    return default if value in (None, "") else value


def text_len(config) -> int:
    return int(_get(config.data, "text_len", DEFAULT_TEXT_LEN))


def bev_capture_stride(config) -> int:
    return int(_get(config.data, "bev_capture_stride", DEFAULT_BEV_CAPTURE_STRIDE))


def bev_view(config) -> dict:
    """{"view": "corner"} or {"view": "overhead", "extent": metres}: config.encoders.bev_view (a config
    written before the key existed meant "corner") and, for the overhead view, config.data.bev_extent."""
    from scemos_jax.scene.bev import BEV_VIEWS
    from scemos_jax.scene.overhead import DEFAULT_EXTENT

    view = str(_get(config.encoders, "bev_view", "corner"))
    if view not in BEV_VIEWS:
        raise ScemosError(f"config.encoders.bev_view must be one of {', '.join(BEV_VIEWS)}, got {view!r}")
    if view == "corner":
        return {"view": view}
    extent = float(_get(config.data, "bev_extent", DEFAULT_EXTENT))
    if not (extent > 0 and extent < float("inf")):
        raise ScemosError(f"config.data.bev_extent must be a positive number of metres, got {extent}")
    return {"view": view, "extent": extent}


def text_encoder_spec(config) -> dict:
    """{"kind", "path"} of the config's text encoder (path "" for the bundled MiniLM)."""
    return {"kind": str(config.encoders.text), "path": str(_get(config.encoders, "text_checkpoint", ""))}


def _text_weights(spec: dict) -> tuple[str, str]:
    from scemos_jax.encoders.checkpoint import checkpoint_dir, weights_hash
    from scemos_jax.encoders.text import MINILM_NAME, minilm_path

    if spec["kind"] == "minilm" and not spec["path"]:
        folder = checkpoint_dir(minilm_path())
        return MINILM_NAME, weights_hash(folder)
    if not spec["path"]:
        raise ScemosError(f"text encoder {spec['kind']!r} needs config.encoders.text_checkpoint (a checkpoint folder)")
    folder = checkpoint_dir(spec["path"])
    return folder.name, weights_hash(folder)


def _bev_weights(config) -> tuple[str, str]:
    from scemos_jax.encoders.checkpoint import checkpoint_dir, weights_hash

    path = str(_get(config.encoders, "bev_checkpoint", ""))
    if not path:
        raise ScemosError("encoders.bev = 'dinov2' needs config.encoders.bev_checkpoint (a dinov2 checkpoint "
                          "folder); the offline default is encoders.bev = 'cnn'")
    folder = checkpoint_dir(path)
    return folder.name, weights_hash(folder)


def mitsuba_variant() -> str:
    from scemos_jax.scene.mitsuba_variant import select_variant

    return select_variant(None)


def root_feature_bias(config) -> float:
    """config.data.root_feature_bias; a config written before the key existed meant 1 (plain stds)."""
    return float(_get(config.data, "root_feature_bias", 1.0))


def part_inputs(config, part: str, identity: str | None = None) -> dict:
    """Everything that produces cache part `part` for `config` (the JSON its key hashes)."""
    identity = identity or dataset_identity(str(config.data.root))
    base = {"part": part, "dataset": identity}
    if part == "motion":
        bias = root_feature_bias(config)  # keyed only when not 1, so the older caches of bias 1 stay valid
        return {**base, "fps": float(config.data.fps), "layout": layout.FEATURE_LAYOUT_VERSION, "stats_split": "train",
                **({"root_feature_bias": bias} if bias != 1.0 else {})}
    if part == "heightmap":
        return {**base, "motion": part_key(config, "motion", identity), "grid": int(config.scene.grid),
                "radius": float(config.scene.radius), "ceiling_cut": float(config.scene.ceiling_cut),
                "solid_through_cut": "reads the cut"}  # walls read as walls, not as the floor under them
    if part == "text":
        spec = text_encoder_spec(config)
        name, digest = _text_weights(spec)
        return {**base, "encoder": spec["kind"], "name": name, "weights": digest, "text_len": text_len(config)}
    if part == "bev":
        from scemos_jax.scene.bev import SAMPLER

        view = bev_view(config)
        common = {**base, "size": int(config.data.bev_size), "ceiling_cut": float(config.scene.ceiling_cut),
                  "capture_stride": bev_capture_stride(config), "spp": int(_get(config.data, "bev_spp", DEFAULT_BEV_SPP))}
        if view["view"] == "corner":  # keyed without the view, so the corner caches made before it stay valid
            return {**common, "variant": mitsuba_variant(), "seed": BEV_SEED, "sampler": SAMPLER}
        return {**common, **view, "renderer": "embree-top-surface"}  # no Mitsuba: the same on every machine
    if part == "bevfeat":
        name, digest = _bev_weights(config)
        return {**base, "bev": part_key(config, "bev", identity), "encoder": "dinov2", "name": name, "weights": digest}
    raise ScemosError(f"unknown cache part {part!r} (known: {', '.join(PARTS)})")


def hash_inputs(inputs: dict) -> str:
    return hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()[:16]


def part_key(config, part: str, identity: str | None = None) -> str:
    return hash_inputs(part_inputs(config, part, identity))


def cache_root(config) -> str:
    explicit = str(_get(config.data, "cache_dir", ""))
    return os.path.abspath(explicit or os.path.join(str(config.data.root), "cache"))


def check_cache_location(config) -> None:
    """The cache is written beside the data, never among it: config.data.cache_dir may be the default
    DATA/cache or any folder apart from the dataset, not the dataset itself, a folder inside it or
    one that contains it (its parts would land among the user's files)."""
    from scemos_jax.folder_safety import UnsafeOutput, overlap

    root, where = os.path.abspath(str(config.data.root)), cache_root(config)
    how = overlap(where, root)
    if how is not None and where != os.path.join(root, "cache"):
        raise UnsafeOutput(f"config.data.cache_dir {where} {how} the dataset {root}; leave it unset (the cache "
                           f"then lives in {os.path.join(root, 'cache')}) or pick a folder outside the dataset")


def part_dir(config, part: str, identity: str | None = None) -> str:
    return os.path.join(cache_root(config), f"{part}-{part_key(config, part, identity)}")


def is_complete(directory: str) -> bool:
    return os.path.isfile(os.path.join(directory, META))


def parts_needed(config) -> list[str]:
    """The cache parts that training `config.task` reads."""
    task = str(config.get("task", ""))
    parts = ["motion"]
    if task == "tokenizer" and config.scene.repr == "heightmap" and bool(_get(config.data, "cache_heightmaps", False)):
        parts.append("heightmap")
    if task in ("planner", "evaluator"):
        parts.append("text")
    if task == "planner":
        parts.append("bev")
        if str(config.encoders.bev) == "dinov2":
            parts.append("bevfeat")
    return parts


# ------------------------------------------------------------------------------- check_cache


def prepare_command(config) -> str:
    """The exact `scemos prepare` command line that fills the cache `config` reads."""
    from scemos_jax import configs

    task, variant = str(config.get("task", "")), str(config.get("variant", "paper"))
    spec = f"{task}:{variant}"  # a shipped config by name: the command works from any folder
    words = ["scemos", "prepare", "--config", spec]
    overrides = {"data.root": str(config.data.root)}
    try:
        defaults = configs.load_config(spec)
        for key in configs.config_differences(defaults, config):
            if key.split(".")[0] in ("data", "scene", "encoders") and key != "data.root":
                value = config
                for name in key.split("."):
                    value = value[name]
                overrides[key] = value if not isinstance(value, bool) else str(value).lower()
    except ScemosError:
        pass  # an unknown task or variant: the spec above is still the right shape
    words += [f"--config.{k}={v}" for k, v in overrides.items()]
    return " ".join(shlex.quote(w) for w in words)


def check_cache(config) -> None:
    """Raise ScemosError naming the missing parts and the `scemos prepare` command that fills them."""
    from scemos_jax.dataset.validate import require_valid_dataset

    if not str(config.data.get("root", "")):
        raise ScemosError("config.data.root is not set; pass --config.data.root=DATA")
    require_valid_dataset(str(config.data.root), float(config.data.fps))  # annotations are read from it
    identity = dataset_identity(str(config.data.root))
    missing = [p for p in parts_needed(config) if not is_complete(part_dir(config, p, identity))]
    if missing:
        raise ScemosError(f"the feature cache of {config.data.root} lacks {', '.join(missing)} for this config; "
                          f"run: {prepare_command(config)}")


# ----------------------------------------------------------------------------------- readers


def read_meta(directory: str) -> dict:
    path = os.path.join(directory, META)
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except FileNotFoundError:
        raise DataError(f"{path}: cache part is missing or incomplete (run `scemos prepare`)") from None
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise DataError(f"{path}: not valid JSON ({type(exc).__name__}: {exc})") from None


def load_array(directory: str, name: str, mmap: bool = True) -> np.ndarray:
    path = os.path.join(directory, name)
    try:
        return load_npy(path, mmap_mode="r" if mmap else None)
    except FileNotFoundError:
        raise DataError(f"{path}: cache file is missing (run `scemos prepare`)") from None
    except ValueError as exc:
        raise DataError(f"{path}: unreadable cache array ({exc})") from None


class MotionCache:
    """Model-rate features of every sequence: `features` (N, 263) f32 and `root` (N, 3) f64 (x, z, yaw)
    memory-mapped, rows [offset, offset + length) per sequence; `stats` of the train split."""

    def __init__(self, directory: str):
        self.directory = directory
        self.meta = read_meta(directory)
        self.sequences: list[dict[str, Any]] = self.meta["sequences"]
        self.by_id = {s["id"]: i for i, s in enumerate(self.sequences)}
        self.features = load_array(directory, "features.npy")
        self.root = load_array(directory, "root.npy")
        self.stats: NormStats = load_stats(os.path.join(directory, "stats.npz"))
        self.fps = float(self.meta["inputs"]["fps"])

    def rows(self, index: int) -> slice:
        s = self.sequences[index]
        return slice(int(s["offset"]), int(s["offset"]) + int(s["length"]))

    def indices(self, split: str) -> list[int]:
        return [i for i, s in enumerate(self.sequences) if s["split"] == split]


class TextCache:
    """Unique annotation texts -> `features` (U, Lt, D) f32 and `mask` (U, Lt) bool."""

    def __init__(self, directory: str):
        self.directory = directory
        self.meta = read_meta(directory)
        self.texts: list[str] = self.meta["texts"]
        self.row = {t: i for i, t in enumerate(self.texts)}
        self.features = load_array(directory, "features.npy")
        self.mask = load_array(directory, "mask.npy")

    def lookup(self, text: str) -> int:
        try:
            return self.row[text]
        except KeyError:
            raise DataError(f"{self.directory}: text {text!r} is not in the text cache (re-run `scemos prepare`)") from None


class BevCache:
    """BEV renders every `stride` capture frames: `images` (M, S, S, 3) uint8, `poses` (M, 3) (x, z, yaw),
    per sequence rows [offset, offset + count) for capture frames 0, stride, 2·stride, ..."""

    def __init__(self, directory: str, features_dir: str | None = None):
        self.directory = directory
        self.meta = read_meta(directory)
        self.stride = int(self.meta["inputs"]["capture_stride"])
        self.by_id = {s["id"]: s for s in self.meta["sequences"]}
        self.images = load_array(directory, "images.npy")
        self.poses = load_array(directory, "poses.npy")
        self.features = load_array(features_dir, "features.npy") if features_dir else None

    def row(self, seq_id: str, capture_frame: int) -> int:
        """Row of the render at or before `capture_frame` of sequence `seq_id`."""
        s = self.by_id[seq_id]
        k = min(max(int(capture_frame), 0) // self.stride, int(s["count"]) - 1)
        return int(s["offset"]) + k
