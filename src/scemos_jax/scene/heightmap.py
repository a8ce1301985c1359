"""Body-frame height maps of a scene (docs/conventions.md), ray cast with Embree.

Cell (i, j) of a g×g map has its centre at forward offset v_i and left offset u_j from the root's
ground projection, v_k = u_k = ((k + 0.5)/g · 2 − 1)·r: row i runs from behind to ahead, column j
from the body's right to its left. With yaw θ, forward = (sin θ, cos θ) and left = (cos θ, −sin θ)
in world (x, z). The value is the y of the highest surface under the cell centre below the ceiling
cut (rays start at y = ceiling_cut and go straight down), and 0.0 where the ray hits nothing.
A cell whose ray starts inside a solid that rises above the cut (a wall) reads the cut itself:
solid to the top, not the floor under the wall. Inside is told by the facing of the first hits
(outward-facing normals): going down, a face seen from above that faces down; or, for a wall
sunk into the floor (whose floor face is hit first), going up, a face that faces up.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from scemos_jax.errors import ScemosError
from scemos_jax.scene.mesh_io import load_mesh
from scemos_jax.scene.raycast import MISS_DISTANCE, VerticalCaster


def cell_offsets(grid: int, radius: float) -> np.ndarray:
    """Cell-centre offsets ((k + 0.5)/g · 2 − 1)·r for k = 0..g−1, shape (g,) float64 metres."""
    k = np.arange(grid, dtype=np.float64)
    return ((k + 0.5) / grid * 2.0 - 1.0) * radius


def check_poses(xz: Any, yaw: Any) -> tuple[np.ndarray, np.ndarray]:
    """Validate root positions (N, 2) and headings (N,); returns float64 copies."""
    xz = np.asarray(xz, dtype=np.float64)
    yaw = np.asarray(yaw, dtype=np.float64)
    if xz.ndim != 2 or xz.shape[1] != 2:
        raise ScemosError(f"xz must have shape (N, 2) (world x, z of the root), got {xz.shape}")
    if yaw.shape != (xz.shape[0],):
        raise ScemosError(f"yaw must have shape ({xz.shape[0]},) to match xz, got {yaw.shape}")
    if not (np.isfinite(xz).all() and np.isfinite(yaw).all()):
        raise ScemosError("xz and yaw must be finite (found NaN or infinity)")
    return xz, yaw


def body_frame_points(xz: np.ndarray, yaw: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World x and z, each (N, g, g) float32, of the cells at forward offset offsets[i], left offsets[j]."""
    s = np.sin(yaw)[:, None, None]
    c = np.cos(yaw)[:, None, None]
    v = offsets[None, :, None]  # forward, along rows
    u = offsets[None, None, :]  # left, along columns
    # root + v·(sin θ, cos θ) + u·(cos θ, −sin θ), by broadcasting.
    x = xz[:, 0, None, None] + v * s + u * c
    z = xz[:, 1, None, None] + v * c - u * s
    return x.astype(np.float32), z.astype(np.float32)


class HeightMapSampler:
    """Samples g×g body-frame height maps of one scene.

    mesh: a `trimesh.Trimesh`, a path, or anything `load_mesh` accepts. grid: cells per side.
    radius: half-width of the map in metres. ceiling_cut: y (metres) where the rays start.
    threads: Embree worker threads (default: up to 2).
    """

    def __init__(self, mesh: Any, grid: int = 32, radius: float = 0.6, ceiling_cut: float = 2.0,
                 threads: int | None = None):
        if int(grid) < 1:
            raise ScemosError(f"grid must be a positive number of cells, got {grid}")
        if not radius > 0:
            raise ScemosError(f"radius must be positive (metres), got {radius}")
        self.mesh = load_mesh(mesh)
        self.grid = int(grid)
        self.radius = float(radius)
        self.ceiling_cut = float(ceiling_cut)
        self.offsets = cell_offsets(self.grid, self.radius)
        self.caster = VerticalCaster(self.mesh, threads=threads)

    def sample_points(self, xz: Any, yaw: Any) -> np.ndarray:
        """World (x, z) of every cell centre: (N, g, g, 2) float32 metres, [..., 0] = x, [..., 1] = z."""
        xz, yaw = check_poses(xz, yaw)
        x, z = body_frame_points(xz, yaw, self.offsets)
        return np.stack([x, z], axis=-1)

    def ray_origins(self, xz: Any, yaw: Any) -> np.ndarray:
        """Ray origins (N·g·g, 3) float32 at y = ceiling_cut, in row-major cell order."""
        xz, yaw = check_poses(xz, yaw)
        x, z = body_frame_points(xz, yaw, self.offsets)
        origins = np.empty(x.shape + (3,), np.float32)
        origins[..., 0] = x
        origins[..., 1] = self.ceiling_cut
        origins[..., 2] = z
        return origins.reshape(-1, 3)

    def sample(self, xz: Any, yaw: Any) -> np.ndarray:
        """Height maps (N, g, g) float32 metres for roots xz (N, 2) and headings yaw (N,) radians."""
        n = np.shape(xz)[0] if np.ndim(xz) >= 1 else 0
        origins = self.ray_origins(xz, yaw)
        dist, _, down_normal_y = self.caster.cast(origins, dy=-1.0)
        up_dist, _, up_normal_y = self.caster.cast(origins, dy=1.0)
        heights = np.where(dist < MISS_DISTANCE, np.float32(self.ceiling_cut) - dist, np.float32(0.0))
        inside = ((dist < MISS_DISTANCE) & (down_normal_y < 0)) | ((up_dist < MISS_DISTANCE) & (up_normal_y > 0))
        heights = np.where(inside, np.float32(self.ceiling_cut), heights)
        return heights.astype(np.float32, copy=False).reshape(n, self.grid, self.grid)

    def close(self) -> None:
        self.caster.close()
