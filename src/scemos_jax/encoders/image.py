"""Frozen DINOv2 image encoder: uint8 images (B, H, W, 3) -> 7×7 pooled patch features (B, 49, D).

Pre-processing (inside the jitted function): resize so the shorter side is `resize_to` px (bicubic
with antialiasing, PIL's filter, as the DINOv2 image processor uses), centre crop to `crop`
(224), scale to [0, 1], ImageNet mean/std normalisation. After DINOv2 the CLS and register tokens
are dropped, the patch grid (16×16 at 224 with patch 14) is average-pooled to `grid`×`grid` bins
exactly as torch's adaptive_avg_pool2d (overlapping bins) and flattened row-major.
"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from scemos_jax.encoders import dinov2
from scemos_jax.encoders.bicubic import resize_bicubic
from scemos_jax.encoders.checkpoint import checkpoint_dir, weights_hash
from scemos_jax.encoders.pooling import adaptive_avg_pool2d
from scemos_jax.errors import ScemosError

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)


def resized_shape(height: int, width: int, shorter: int) -> tuple[int, int]:
    """Size after scaling the shorter side to `shorter` px (the longer side rounded down as HF does)."""
    if height <= width:
        return shorter, int(width * shorter / height)
    return int(height * shorter / width), shorter


def preprocess(images: jnp.ndarray, resize_to: int = 224, crop: int = 224) -> jnp.ndarray:
    """uint8 (B, H, W, 3) -> normalised float32 (B, crop, crop, 3)."""
    x = images.astype(jnp.float32)
    h, w = images.shape[1], images.shape[2]
    new_h, new_w = resized_shape(h, w, resize_to)
    if (new_h, new_w) != (h, w):
        x = jnp.clip(resize_bicubic(x, size=(new_h, new_w), antialias=True), 0.0, 255.0)
    top, left = (new_h - crop) // 2, (new_w - crop) // 2
    x = x[:, top : top + crop, left : left + crop] / 255.0
    return (x - IMAGENET_MEAN) / IMAGENET_STD


class ImageEncoder:
    """DINOv2 + pre-processing + 7×7 pooling; `encode` runs jitted batches of a fixed size."""

    def __init__(self, module: dinov2.Dinov2Encoder, params, name: str, pretrained: bool, path: Path | None = None,
                 crop: int = 224, resize_to: int | None = None, grid: int = 7, batch_size: int = 8):
        settings = module.settings
        if crop < settings.patch_size * grid:
            raise ScemosError(f"crop {crop} px gives fewer than {grid}x{grid} patches of {settings.patch_size} px")
        if resize_to is not None and resize_to < crop:
            raise ScemosError(f"resize_to {resize_to} px is smaller than the {crop} px crop")
        self.module, self.params, self.name, self.pretrained, self.path = module, params, name, pretrained, path
        self.crop, self.resize_to, self.grid, self.batch_size = crop, resize_to or crop, grid, batch_size
        self.dim = settings.hidden_size
        self._skip = 1 + settings.num_register_tokens
        self._encode = jax.jit(self._forward)

    def _forward(self, params, images: jnp.ndarray) -> jnp.ndarray:
        x = preprocess(images, self.resize_to, self.crop)
        tokens = self.module.apply({"params": params}, x)[:, self._skip :]
        side = self.crop // self.module.settings.patch_size
        grid = tokens.reshape(tokens.shape[0], side, side, self.dim)
        return adaptive_avg_pool2d(grid, self.grid, self.grid).reshape(tokens.shape[0], self.grid * self.grid, self.dim)

    @cached_property
    def weights_hash(self) -> str:
        """sha256 of the weight files, or of the random parameters for an unloaded model."""
        if self.path is not None:
            return weights_hash(self.path)
        import hashlib

        digest = hashlib.sha256()
        for leaf in jax.tree_util.tree_leaves(self.params):
            digest.update(np.asarray(leaf).tobytes())
        return digest.hexdigest()

    def encode(self, images: np.ndarray) -> np.ndarray:
        """uint8 (B, H, W, 3) RGB -> (B, grid*grid, D) float32."""
        images = np.asarray(images)
        if images.ndim != 4 or images.shape[-1] != 3:
            raise ScemosError(f"image encoder expects uint8 images of shape (B, H, W, 3), got {images.shape}")
        if images.dtype != np.uint8:
            raise ScemosError(f"image encoder expects uint8 images, got dtype {images.dtype}")
        if images.shape[1] < 1 or images.shape[2] < 1:
            raise ScemosError(f"image encoder got empty images of shape {images.shape}")
        count = len(images)
        out = np.zeros((count, self.grid * self.grid, self.dim), np.float32)
        starts = range(0, count, self.batch_size)
        for start in tqdm(starts, desc=f"encode images ({self.name})", disable=len(starts) < 4, leave=False):
            chunk = images[start : start + self.batch_size]
            n = len(chunk)
            # pad the last chunk so the jitted function compiles once per image size
            padded = np.concatenate([chunk, np.zeros((self.batch_size - n, *chunk.shape[1:]), np.uint8)])
            out[start : start + n] = np.asarray(self._encode(self.params, padded)[:n])
        return out


def load_image_encoder(path: str | Path, **kwargs) -> ImageEncoder:
    """A pretrained DINOv2 checkpoint folder (e.g. dinov2-base) as an ImageEncoder."""
    folder = checkpoint_dir(path)
    module, params = dinov2.load(folder)
    return ImageEncoder(module, params, folder.name, True, folder, **kwargs)


def random_image_encoder(settings: dinov2.Dinov2Settings, seed: int = 0, **kwargs) -> ImageEncoder:
    """An untrained DINOv2 (benchmarks and tests only: its features carry almost no layout)."""
    module = dinov2.Dinov2Encoder(settings)
    image = jnp.zeros((1, settings.image_size, settings.image_size, settings.num_channels), jnp.float32)
    shapes = jax.eval_shape(lambda: module.init(jax.random.PRNGKey(0), image))["params"]
    return ImageEncoder(module, random_params(shapes, seed), f"random-dinov2-d{settings.hidden_size}", False, None, **kwargs)


def random_params(shapes, seed: int):
    """HF-style initial values from numpy (compiling flax's init costs seconds): N(0, 0.02) weights,
    zero biases, unit norm and layer scales. Deterministic given `seed`."""
    rng = np.random.default_rng(seed)

    def fill(path, leaf):
        name = str(getattr(path[-1], "key", path[-1]))
        if name == "bias":
            return jnp.zeros(leaf.shape, jnp.float32)
        if name == "scale" or name.startswith("layer_scale"):
            return jnp.ones(leaf.shape, jnp.float32)
        return jnp.asarray(rng.normal(0.0, 0.02, leaf.shape).astype(np.float32))

    return jax.tree_util.tree_map_with_path(fill, shapes)
