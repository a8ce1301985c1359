"""Embeddings from the trained evaluator (W/evaluator): motions (behind FID, diversity and the
text-to-motion metrics) and texts (behind R-precision and MM-Dist)."""

from __future__ import annotations

import jax
import numpy as np

from scemos_jax.motion import features_from_joints


class MotionEmbedder:
    """`embed(motions, fps) -> (N, embed_dim)`: joints (T, 22, 3) -> normalised features, the first
    `window` frames (zero-padded with a mask, as in training) -> the evaluator's motion embedding."""

    def __init__(self, evaluator_workdir, stats):
        from scemos_jax.train.checkpoint import restore_model

        self._setup(*restore_model(evaluator_workdir, expected_task="evaluator"), stats)

    @classmethod
    def from_variables(cls, config, variables, stats) -> "MotionEmbedder":
        """The embedder of an evaluator given as (config, variables) (exported weights)."""
        embedder = cls.__new__(cls)
        embedder._setup(config, variables, stats)
        return embedder

    def _setup(self, config, variables, stats) -> None:
        from scemos_jax.models.registry import build_model

        self.config = config
        self.model = build_model("evaluator", self.config)
        self.window = int(self.config.data.window)
        self.mean, self.std = np.asarray(stats.mean, np.float32), np.asarray(stats.std, np.float32)
        params = {"params": variables["params"]}
        self._encode = jax.jit(lambda x, m: self.model.apply(params, x, m, method=self.model.encode_motion))
        self._encode_text = jax.jit(lambda t, m: self.model.apply(params, t, m, method=self.model.encode_text))
        self.text_len = int(self.config.data.text_len)

    def embed_texts(self, texts, text_encoder, batch: int = 32) -> np.ndarray:
        """(N, embed_dim) text embeddings; `text_encoder` must be the one the evaluator was trained on."""
        features, mask = text_encoder.encode(list(texts), self.text_len)
        out = []
        for i in range(0, len(features), batch):  # fixed batch shape: one compile
            t, m = features[i:i + batch], mask[i:i + batch]
            fill = batch - len(t)
            t = np.concatenate([t, np.zeros((fill,) + t.shape[1:], np.float32)])
            m = np.concatenate([m, np.ones((fill, m.shape[1]), bool)])
            out.append(np.asarray(self._encode_text(t, m))[:batch - fill])
        return np.concatenate(out).astype(np.float64)

    def embed(self, motions, fps: float, batch: int = 32) -> np.ndarray:
        rows, masks = [], []
        for joints in motions:
            f = (features_from_joints(np.asarray(joints, np.float64), fps)[0] - self.mean) / self.std
            n = min(len(f), self.window)
            x = np.zeros((self.window, f.shape[-1]), np.float32)
            x[:n] = f[:n]
            rows.append(x)
            masks.append(np.arange(self.window) < n)
        out = []
        for i in range(0, len(rows), batch):  # fixed batch shape: one compile
            x, m = np.stack(rows[i:i + batch]), np.stack(masks[i:i + batch])
            fill = batch - len(x)
            x = np.concatenate([x, np.zeros((fill,) + x.shape[1:], np.float32)])
            m = np.concatenate([m, np.ones((fill, self.window), bool)])
            out.append(np.asarray(self._encode(x, m))[:batch - fill])
        return np.concatenate(out).astype(np.float64)
