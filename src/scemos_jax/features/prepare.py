"""Fill the feature cache a config reads (`scemos prepare`): motion features and statistics, height
maps, text features, BEV renders and their DINOv2 features. Layout and keys: features/cache.py.

Each part is built only when its keyed folder is incomplete (idempotent), in chunks (resumable),
with the per-sequence work of motion, height maps and BEV renders spread over a process pool.
"""

from __future__ import annotations

import os
import sys
from typing import Callable

import numpy as np

from scemos_jax.dataset.reader import open_dataset
from scemos_jax.dataset.validate import require_valid_dataset
from scemos_jax.errors import DataError
from scemos_jax.features import cache, chunked
from scemos_jax.folder_safety import folder_lock

MOTION_CHUNK = 32        # sequences per chunk
HEIGHTMAP_CHUNK = 16
BEV_CHUNK = 2
TEXT_CHUNK = 256         # texts per chunk
BEVFEAT_CHUNK = 64       # images per chunk


# ------------------------------------------------------------------ chunk workers (top level)


def motion_chunk(root: str, fps: float, i0: int, i1: int) -> dict:
    from scemos_jax.features.windows import sequence_motion

    seqs = list(open_dataset(root).sequences())[i0:i1]
    feats, roots, lengths, origins = [], [], [], []
    for s in seqs:
        if s.length < 2:
            raise DataError(f"{root}: sequence {s.id!r} has {s.length} frames; features need at least 2")
        m = sequence_motion(np.asarray(s.joints), s.fps, fps)
        feats.append(m.features)
        roots.append(m.root)
        lengths.append(len(m.features))
        origins.append((m.origin.x, m.origin.z, m.origin.yaw))
    return {"features": np.concatenate(feats).astype(np.float32), "root": np.concatenate(roots),
            "lengths": np.asarray(lengths, np.int64), "origins": np.asarray(origins, np.float64)}


def heightmap_chunk(root: str, motion_dir: str, grid: int, radius: float, cut: float, i0: int, i1: int) -> dict:
    from scemos_jax.scene.heightmap import HeightMapSampler

    ds, motion = open_dataset(root), cache.MotionCache(motion_dir)
    samplers: dict[str, HeightMapSampler] = {}
    maps = []
    for i in range(i0, i1):
        scene_id = motion.sequences[i]["scene_id"]
        if scene_id not in samplers:
            samplers[scene_id] = HeightMapSampler(ds.scene(scene_id).mesh, grid, radius, cut, threads=1)
        pose = np.asarray(motion.root[motion.rows(i)])
        maps.append(samplers[scene_id].sample(pose[:, :2], pose[:, 2]))
    return {"maps": np.concatenate(maps).astype(np.float32)}


def bev_poses(joints: np.ndarray, stride: int) -> np.ndarray:
    """(K, 3) root (x, z, yaw) at capture frames 0, stride, 2·stride, ... of joints (T, 22, 3)."""
    from scemos_jax.motion.heading import body_heading

    frames = np.arange(0, len(joints), int(stride))
    yaw = np.asarray(body_heading(np.asarray(joints, np.float64)))[frames]
    return np.stack([joints[frames, 0, 0], joints[frames, 0, 2], yaw], axis=-1).astype(np.float64)


def bev_chunk(root: str, size: int, cut: float, stride: int, spp: int, variant: str | None, view: str,
              extent: float | None, i0: int, i1: int) -> dict:
    from scemos_jax.scene.bev import make_bev_renderer

    ds = open_dataset(root)
    renderers: dict = {}
    images, poses, counts = [], [], []
    for s in list(ds.sequences())[i0:i1]:
        if s.scene_id not in renderers:
            renderers[s.scene_id] = make_bev_renderer(ds.scene(s.scene_id), view, size=size, ceiling_cut=cut, spp=spp,
                                                      variant=variant, extent=extent)
        p = bev_poses(np.asarray(s.joints), stride)
        images += [renderers[s.scene_id].render(q[:2], float(q[2]), seed=cache.BEV_SEED) for q in p]
        poses.append(p)
        counts.append(len(p))
    return {"images": np.stack(images).astype(np.uint8), "poses": np.concatenate(poses),
            "counts": np.asarray(counts, np.int64)}


# ----------------------------------------------------------------------------------- parts


def _sequence_records(ds) -> list[dict]:
    return [{"id": s.id, "scene_id": s.scene_id, "split": s.split, "fps": s.fps, "capture_length": s.length}
            for s in ds.sequences()]


def build_motion(config, directory: str, inputs: dict, workers: int, progress: bool) -> None:
    from scemos_jax.motion import compute_stats, save_stats

    root = str(config.data.root)
    ds = open_dataset(root)
    paths = chunked.build_chunks(directory, len(ds), MOTION_CHUNK, motion_chunk, (root, float(config.data.fps)),
                                 "motion features", workers, progress)
    chunked.assemble(directory, paths, ["features", "root"])
    lengths, origins = chunked.chunk_arrays(paths, "lengths"), chunked.chunk_arrays(paths, "origins")
    records, offset = _sequence_records(ds), 0
    for r, n, o in zip(records, lengths, origins):
        r.update(offset=offset, length=int(n), origin=[float(v) for v in o])
        offset += int(n)
    features = np.load(os.path.join(directory, "features.npy"), mmap_mode="r")
    train = [features[r["offset"]:r["offset"] + r["length"]] for r in records if r["split"] == "train"]
    if not train:
        raise DataError(f"{root}: the train split has no sequences; normalisation statistics need some")
    save_stats(os.path.join(directory, "stats.npz"), compute_stats(train, cache.root_feature_bias(config)))
    chunked.finish(directory, {"inputs": inputs, "sequences": records})


def build_heightmap(config, directory: str, inputs: dict, workers: int, progress: bool) -> None:
    root = str(config.data.root)
    motion_dir = cache.part_dir(config, "motion")
    n = len(cache.MotionCache(motion_dir).sequences)
    args = (root, motion_dir, int(config.scene.grid), float(config.scene.radius), float(config.scene.ceiling_cut))
    paths = chunked.build_chunks(directory, n, HEIGHTMAP_CHUNK, heightmap_chunk, args, "height maps", workers, progress)
    chunked.assemble(directory, paths, ["maps"])
    chunked.finish(directory, {"inputs": inputs})


def annotation_texts(ds) -> list[str]:
    """Unique annotation texts of every split, sorted (the text cache's row order)."""
    return sorted({a.text for s in ds.sequences() for a in s.annotations})


def text_chunk_encoder(config) -> Callable:
    from scemos_jax.encoders.text import load_text_encoder

    spec = cache.text_encoder_spec(config)
    encoder = load_text_encoder(spec["kind"], spec["path"] or None)
    length = cache.text_len(config)

    def encode(texts: list[str], i0: int, i1: int) -> dict:
        features, mask = encoder.encode(texts[i0:i1], max_length=length)
        return {"features": features.astype(np.float32), "mask": mask.astype(bool)}

    return encode


def build_text(config, directory: str, inputs: dict, workers: int, progress: bool) -> None:
    texts = annotation_texts(open_dataset(str(config.data.root)))
    if not texts:
        raise DataError(f"{config.data.root}: no annotation texts to encode")
    encode = text_chunk_encoder(config)  # one jitted encoder in this process: no pool
    paths = chunked.build_chunks(directory, len(texts), TEXT_CHUNK, encode, (texts,), "text features", 1, progress)
    chunked.assemble(directory, paths, ["features", "mask"])
    chunked.finish(directory, {"inputs": inputs, "texts": texts})


def build_bev(config, directory: str, inputs: dict, workers: int, progress: bool) -> None:
    root = str(config.data.root)
    ds = open_dataset(root)
    args = (root, inputs["size"], inputs["ceiling_cut"], inputs["capture_stride"], inputs["spp"], inputs.get("variant"),
            inputs.get("view", "corner"), inputs.get("extent"))
    paths = chunked.build_chunks(directory, len(ds), BEV_CHUNK, bev_chunk, args, "BEV renders", workers, progress)
    chunked.assemble(directory, paths, ["images", "poses"])
    records, offset = _sequence_records(ds), 0
    for r, n in zip(records, chunked.chunk_arrays(paths, "counts")):
        r.update(offset=offset, count=int(n))
        offset += int(n)
    chunked.finish(directory, {"inputs": inputs, "sequences": records})


def build_bevfeat(config, directory: str, inputs: dict, workers: int, progress: bool) -> None:
    from scemos_jax.encoders.image import load_image_encoder

    images = cache.load_array(cache.part_dir(config, "bev"), "images.npy")
    encoder = load_image_encoder(str(config.encoders.bev_checkpoint))

    def encode(i0: int, i1: int) -> dict:
        return {"features": encoder.encode(np.asarray(images[i0:i1])).astype(np.float32)}

    paths = chunked.build_chunks(directory, len(images), BEVFEAT_CHUNK, encode, (), "BEV features", 1, progress)
    chunked.assemble(directory, paths, ["features"])
    chunked.finish(directory, {"inputs": inputs})


BUILDERS = {"motion": build_motion, "heightmap": build_heightmap, "text": build_text, "bev": build_bev,
            "bevfeat": build_bevfeat}
# Parts are built in this order: height maps read the motion part, BEV features the BEV renders.
ORDER = ("motion", "heightmap", "text", "bev", "bevfeat")


def prepare(config, parts: list[str] | None = None, workers: int | None = None, progress: bool = True,
            log: Callable[[str], None] | None = None) -> dict[str, str]:
    """Build every missing part of `parts` (default: what `config.task` reads).

    Returns {part: "built" | "up to date"}; `log` receives one line per part (default: stderr).
    """
    log = log or (lambda line: print(line, file=sys.stderr, flush=True))
    cache.check_cache_location(config)  # first: refusing costs nothing
    workers = max(1, int(workers or os.cpu_count() or 1))
    require_valid_dataset(str(config.data.root), float(config.data.fps))  # before any part is built
    wanted = list(parts or cache.parts_needed(config))
    identity = cache.dataset_identity(str(config.data.root))
    done: dict[str, str] = {}
    for part in [p for p in ORDER if p in wanted]:
        directory = cache.part_dir(config, part, identity)
        if cache.is_complete(directory):
            done[part] = "up to date"
            log(f"{part}: up to date ({directory})")
            continue
        with folder_lock(directory):  # one builder per part; creates the folder
            if cache.is_complete(directory):  # another process finished it while we looked
                done[part] = "up to date"
                log(f"{part}: up to date ({directory})")
                continue
            BUILDERS[part](config, directory, cache.part_inputs(config, part, identity), workers, progress)
        done[part] = "built"
        log(f"{part}: built ({directory})")
    return done
