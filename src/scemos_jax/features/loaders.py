"""Per-example loaders of the training streams: record index -> dict of fixed-shape numpy arrays.

They run inside grain's worker processes, so they hold only paths, small index arrays and
settings; memory maps, text/BEV caches and Embree samplers open lazily in each process (and are
dropped when the loader is pickled into a worker). Index −1 is padding (eval batches): zeros and
weight 0.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from scemos_jax.features import cache
from scemos_jax.features.windows import token_map_frames
from scemos_jax.motion import layout


class LazyLoader:
    """Base: `_open()` builds per-process state on first use; pickling drops it."""

    _state: dict | None = None

    def __getstate__(self):
        d = dict(self.__dict__)
        d["_state"] = None
        return d

    @property
    def state(self) -> dict:
        if self._state is None:
            self._state = self._open()
        return self._state

    def _open(self) -> dict:
        return {}


class SceneSensor(LazyLoader):
    """Per-token scene input of a window: height maps (T, g, g) or voxels (T, g, g, g) float32."""

    def __init__(self, root: str, repr_: str, grid: int, radius: float, ceiling_cut: float,
                 voxel_height: float, heightmap_dir: str | None):
        self.root, self.repr, self.grid, self.radius = root, repr_, int(grid), float(radius)
        self.ceiling_cut, self.voxel_height, self.heightmap_dir = float(ceiling_cut), float(voxel_height), heightmap_dir

    def _open(self) -> dict:
        from scemos_jax.dataset.reader import open_dataset

        maps = cache.load_array(self.heightmap_dir, "maps.npy") if self.heightmap_dir else None
        return {"dataset": open_dataset(self.root), "samplers": {}, "maps": maps}

    def _sampler(self, scene_id: str):
        samplers = self.state["samplers"]
        if scene_id not in samplers:
            mesh = self.state["dataset"].scene(scene_id).mesh
            if self.repr == "voxel":
                from scemos_jax.scene.occupancy import OccupancySampler
                samplers[scene_id] = OccupancySampler(mesh, self.grid, self.radius, self.voxel_height, threads=1)
            else:
                from scemos_jax.scene.heightmap import HeightMapSampler
                samplers[scene_id] = HeightMapSampler(mesh, self.grid, self.radius, self.ceiling_cut, threads=1)
        return samplers[scene_id]

    def sense(self, scene_id: str, poses: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """poses (T, 3) root (x, z, yaw) of each token's map frame; rows: their motion-cache rows."""
        if self.repr == "heightmap" and self.state["maps"] is not None:
            return np.asarray(self.state["maps"][rows], np.float32)
        out = self._sampler(scene_id).sample(poses[:, :2], poses[:, 2])
        return out.astype(np.float32)


class WindowLoader(LazyLoader):
    """VQ-VAE (and refiner) windows. records (M, 2): (sequence index in the motion cache, start)."""

    def __init__(self, motion_dir: str, records: np.ndarray, window: int, frames_per_token: int,
                 sensor: SceneSensor | None, tokens_dir: str | None = None):
        self.motion_dir, self.records = motion_dir, np.asarray(records, np.int64)
        self.window, self.fpt, self.sensor, self.tokens_dir = int(window), int(frames_per_token), sensor, tokens_dir

    def _open(self) -> dict:
        from scemos_jax.features.token_store import TokenStore

        motion = cache.MotionCache(self.motion_dir)
        return {"motion": motion, "mean": motion.stats.mean, "std": motion.stats.std,
                "tokens": TokenStore(self.tokens_dir) if self.tokens_dir else None}

    def __call__(self, index: int) -> dict[str, Any]:
        st = self.state
        motion = st["motion"]
        seq, start = (int(v) for v in self.records[index])
        base = motion.rows(seq).start
        rows = slice(base + start, base + start + self.window)
        normed = (np.asarray(motion.features[rows]) - st["mean"]) / st["std"]
        if st["tokens"] is not None:  # refiner: reconstructions in, true trajectory channels out
            rec = st["tokens"].frame_rows(motion.sequences[seq]["id"]) + start
            recon = np.asarray(st["tokens"].recon[rec:rec + self.window], np.float32)
            trajectory = np.concatenate([normed[:, s] for s in layout.TRAJECTORY], axis=-1)
            return {"motion": recon, "trajectory": trajectory.astype(np.float32)}
        # The stats travel with each window: the tokenizer's root loss denormalises with them.
        out = {"motion": normed.astype(np.float32), "norm_mean": st["mean"], "norm_std": st["std"]}
        if self.sensor is not None:
            frames = token_map_frames(start, self.window // self.fpt, self.fpt)
            poses = np.asarray(motion.root[base + frames])
            key = "voxels" if self.sensor.repr == "voxel" else "heightmap"
            out[key] = self.sensor.sense(motion.sequences[seq]["scene_id"], poses, base + frames)
        return out


class PlannerLoader(LazyLoader):
    """Planner rows. records (M, 8): (sequence index, chunk start, chunk end, ends, text row, annotation
    token start, annotation token end, navigation). `__call__(index)` gives the recorded chunk with its
    context (evaluation); `draw(index, rng)` applies the training draws of planner_samples.draw_chunk
    (p_inner_start, p_bos). Every row carries "goal" (3,): planner_samples.span_goal of its chunk."""

    def __init__(self, motion_dir: str, tokens_dir: str, text_dir: str, bev_dir: str, bevfeat_dir: str | None,
                 records: np.ndarray, seq_len: int, window_tokens: int, frames_per_token: int,
                 p_inner_start: float = 0.0, p_bos: float = 0.0):
        self.motion_dir, self.tokens_dir, self.text_dir = motion_dir, tokens_dir, text_dir
        self.bev_dir, self.bevfeat_dir, self.records = bev_dir, bevfeat_dir, np.asarray(records, np.int64)
        self.seq_len, self.window_tokens, self.fpt = int(seq_len), int(window_tokens), int(frames_per_token)
        self.p_inner_start, self.p_bos = float(p_inner_start), float(p_bos)

    def _open(self) -> dict:
        from scemos_jax.features.token_store import TokenStore

        return {"motion": cache.MotionCache(self.motion_dir), "tokens": TokenStore(self.tokens_dir),
                "text": cache.TextCache(self.text_dir), "bev": cache.BevCache(self.bev_dir, self.bevfeat_dir)}

    def __call__(self, index: int) -> dict[str, Any]:
        return self.draw(index, None)

    def goal(self, index: int) -> np.ndarray:
        """(3,) goal of record `index`'s recorded chunk (reads only the root trajectory)."""
        seq, c0, _, _, _, _, a1, _ = (int(v) for v in self.records[index])
        return self._goal(seq, c0, a1)

    def _goal(self, seq: int, chunk_start: int, span_end: int) -> np.ndarray:
        from scemos_jax.features.planner_samples import span_goal

        motion = self.state["motion"]
        root = motion.root[motion.rows(seq)]
        return span_goal(root, chunk_start * self.fpt, span_end * self.fpt - 1, motion.fps)

    def draw(self, index: int, rng: np.random.Generator | None) -> dict[str, Any]:
        """The row of record `index`; rng None: no draws (the recorded chunk, its context kept)."""
        from scemos_jax.features.planner_samples import Span, draw_chunk, planner_row
        from scemos_jax.features.windows import capture_frame_of

        st = self.state
        seq, c0, c1, ends, text_row, a0, a1, _ = (int(v) for v in self.records[index])
        chunk = Span(c0, c1, bool(ends))
        bos = False
        if rng is not None:
            chunk = draw_chunk(chunk, a0, a1, self.window_tokens, self.p_inner_start, rng)
            bos = bool(rng.random() < self.p_bos)
        record = st["motion"].sequences[seq]
        codes = st["tokens"].sequence_codes(record["id"])
        out = planner_row(codes, chunk, self.seq_len, self.window_tokens, st["tokens"].codebook_size, bos)
        out["goal"] = self._goal(seq, chunk.start, a1)
        out["text"] = np.asarray(st["text"].features[text_row], np.float32)
        out["text_mask"] = np.asarray(st["text"].mask[text_row], bool)
        frame = int(capture_frame_of(chunk.start * self.fpt, record["fps"], st["motion"].fps))
        row = st["bev"].row(record["id"], frame)
        if st["bev"].features is not None:
            out["bev"] = np.asarray(st["bev"].features[row], np.float32)
        else:
            out["bev_image"] = np.asarray(st["bev"].images[row], np.uint8)
        return out


class EvaluatorLoader(LazyLoader):
    """Evaluator rows. records (M, 4): (sequence index, first frame, frames, text row); index −1 pads."""

    def __init__(self, motion_dir: str, text_dir: str, records: np.ndarray, window: int):
        self.motion_dir, self.text_dir = motion_dir, text_dir
        self.records, self.window = np.asarray(records, np.int64), int(window)

    def _open(self) -> dict:
        motion = cache.MotionCache(self.motion_dir)
        return {"motion": motion, "text": cache.TextCache(self.text_dir), "mean": motion.stats.mean,
                "std": motion.stats.std}

    def __call__(self, index: int) -> dict[str, Any]:
        st = self.state
        seq, f0, n, text_row = (int(v) for v in self.records[index])
        base = st["motion"].rows(seq).start
        motion = np.zeros((self.window, layout.FEATURE_DIM), np.float32)
        motion[:n] = (np.asarray(st["motion"].features[base + f0:base + f0 + n]) - st["mean"]) / st["std"]
        mask = np.arange(self.window) < n
        return {"motion": motion, "mask": mask, "text": np.asarray(st["text"].features[text_row], np.float32),
                "text_mask": np.asarray(st["text"].mask[text_row], bool)}


class Padded:
    """Wraps a loader for eval streams: index −1 gives zeros shaped like `template` and weight 0."""

    def __init__(self, loader, template: dict[str, np.ndarray]):
        self.loader = loader
        self.template = {k: (v.shape, v.dtype) for k, v in template.items()}

    def __call__(self, index: int) -> dict[str, Any]:
        if int(index) < 0:
            out = {k: np.zeros(s, d) for k, (s, d) in self.template.items()}
            out["weight"] = np.float32(0.0)
            return out
        out = self.loader(int(index))
        out["weight"] = np.float32(1.0)
        return out
