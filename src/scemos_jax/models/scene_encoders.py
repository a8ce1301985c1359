"""Per-token local scene encoders for the tokenizer's decoder (config key `scene.repr`).

Each token t has one local scene input (the map at the last frame of token t−1; the batch already
carries them aligned). Two output forms, picked by the fusion that consumes them:
  vector (B, n_tok, S)        for "concat" and "film"
  cells  (B, n_tok, M, C)     for "cross_attention" (M cells, each a C-vector with its position)
Heights are metres (world y), occupancies 0/1.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from scemos_jax.errors import ScemosError

SCENE_REPRS = ("heightmap", "voxel", "none")
GRID_SIZES = (16, 32, 64)


def check_scene_input(scene: jax.Array | None, repr_: str, grid: int, num_tokens: int) -> None:
    """Raise ScemosError unless `scene` has the shape that `repr_` needs for `num_tokens` tokens."""
    if repr_ == "none":
        return
    if scene is None:
        raise ScemosError(f"scene.repr={repr_!r} needs a per-token scene input, got None")
    want = (num_tokens,) + (grid,) * (2 if repr_ == "heightmap" else 3)
    if tuple(scene.shape[1:]) != want:
        raise ScemosError(f"scene.repr={repr_!r}: expected scene shape (B, {', '.join(map(str, want))}), "
                          f"got {tuple(scene.shape)}")


class HeightmapVector(nn.Module):
    """Flattened height map per token, optionally projected: (B, n, g, g) -> (B, n, g² or proj_dim)."""

    proj_dim: int = 0  # 0 keeps the raw g² heights (the paper's concatenation)

    @nn.compact
    def __call__(self, maps: jax.Array) -> jax.Array:
        flat = maps.reshape(*maps.shape[:2], -1).astype(jnp.float32)
        return nn.Dense(self.proj_dim)(flat) if self.proj_dim else flat


class HeightmapCells(nn.Module):
    """Height map cells as attention memory: (B, n, g, g) -> (B, n, (g/p)², dim).

    Non-overlapping p×p patches (p = patch) are linearly embedded, plus a learned position per cell.
    """

    dim: int = 128
    patch: int = 1

    @nn.compact
    def __call__(self, maps: jax.Array) -> jax.Array:
        b, n, g, _ = maps.shape
        if g % self.patch:
            raise ScemosError(f"height-map grid {g} is not divisible by the patch size {self.patch}")
        m = g // self.patch
        x = maps.reshape(b, n, m, self.patch, m, self.patch).transpose(0, 1, 2, 4, 3, 5)
        x = x.reshape(b, n, m * m, self.patch * self.patch).astype(jnp.float32)
        pos = self.param("cell_pos", nn.initializers.normal(0.02), (m * m, self.dim))
        return nn.Dense(self.dim)(x) + pos


class VoxelEncoder3D(nn.Module):
    """Small 3D conv encoder of a local occupancy grid: (B, n, g, g, g) -> cells (B, n, M, C).

    Stride-2 3×3×3 convs (`widths` channels each) shrink the grid by 2**len(widths); the remaining
    M = (g / 2**len(widths))³ cells carry a learned position embedding.
    """

    widths: tuple[int, ...] = (16, 32, 64)

    @nn.compact
    def __call__(self, vox: jax.Array) -> jax.Array:
        b, n, g = vox.shape[:3]
        x = vox.reshape(b * n, g, g, g, 1).astype(jnp.float32)
        for w in self.widths:
            x = nn.silu(nn.Conv(w, (3, 3, 3), strides=(2, 2, 2), padding="SAME")(x))
        cells = x.reshape(b, n, -1, x.shape[-1])
        pos = self.param("cell_pos", nn.initializers.normal(0.02), cells.shape[2:])
        return cells + pos


class SceneEncoder(nn.Module):
    """Dispatch on `repr_` and on the output form that the fusion wants ("vector" or "cells").

    heightmap+vector: HeightmapVector; heightmap+cells: HeightmapCells; voxel+vector: the 3D conv
    cells mean-pooled and projected to `vector_dim`; voxel+cells: the 3D conv cells. Returns None for
    repr "none".
    """

    repr_: str = "heightmap"
    form: str = "vector"
    proj_dim: int = 0
    vector_dim: int = 256
    cell_dim: int = 128
    cell_patch: int = 1
    voxel_widths: tuple[int, ...] = (16, 32, 64)

    @nn.compact
    def __call__(self, scene: jax.Array | None) -> jax.Array | None:
        if self.repr_ not in SCENE_REPRS:
            raise ScemosError(f"unknown scene.repr {self.repr_!r}; choose one of {list(SCENE_REPRS)}")
        if self.repr_ == "none":
            return None
        if self.repr_ == "heightmap":
            if self.form == "vector":
                return HeightmapVector(self.proj_dim)(scene)
            return HeightmapCells(self.cell_dim, self.cell_patch)(scene)
        cells = VoxelEncoder3D(self.voxel_widths)(scene)
        if self.form == "vector":
            return nn.Dense(self.proj_dim or self.vector_dim)(cells.mean(axis=2))
        return nn.Dense(self.cell_dim)(cells)
