"""Body-frame local occupancy grids (the voxel ablation, A3), by crossing counts along vertical lines.

Grid: g×g×g voxels; voxel (i, j, k) has its centre at forward offset v_i, left offset u_j (the
height map's cells, docs/conventions.md) and height y_k = (k + 0.5)/g · height, so k runs from the floor up.

Method (true occupancy, not a height map): for every (i, j) column a ray starts above the whole
scene and is cast straight down repeatedly through every surface (the next cast starts just below
the last hit). Each hit is a crossing with a sign taken from the face's orientation: a face whose
normal points up is entered (+1), one whose normal points down is left (−1). Walking down the
column, the winding w = max(0, w + sign) is kept, clamped at zero; a voxel centre is solid when
w > 0 just above it. For closed, outward-oriented solids this is the inside test (overlapping
solids stay solid, where plain parity would hollow out their overlap). The clamp makes an inward
facing room shell harmless (its ceiling would otherwise start the count at −1), and an open
upward-facing floor sheet makes the ground below it solid, which is what it means.

Touching solids (a leg under a table top, a box on the floor) have coincident faces that one
column can only see once. So the mesh is split into connected parts (after merging duplicate
vertices) and the parts are spread over a few layers in which no two parts' (padded) bounding
boxes meet; each layer is its own Embree scene, and a voxel is solid when any layer says so.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import trimesh

from scemos_jax.errors import ScemosError
from scemos_jax.scene.heightmap import body_frame_points, cell_offsets, check_poses
from scemos_jax.scene.mesh_io import load_mesh
from scemos_jax.scene.raycast import MISS_DISTANCE, VerticalCaster


class OccupancySampler:
    """Samples (N, g, g, g) boolean occupancy around body roots.

    mesh: anything `load_mesh` accepts. grid: voxels per side. radius: half-width (metres).
    height: top of the grid above y = 0 (metres). max_hits: surfaces followed per column (a column
    crossing more surfaces than this raises). eps: step past a hit before the next cast (metres).
    """

    def __init__(self, mesh: Any, grid: int = 32, radius: float = 0.6, height: float = 1.2,
                 max_hits: int = 32, eps: float = 1e-5, threads: int | None = None):
        if int(grid) < 1 or not radius > 0 or not height > 0:
            raise ScemosError(f"occupancy grid needs grid >= 1, radius > 0, height > 0; got {grid}, {radius}, {height}")
        self.mesh = load_mesh(mesh)
        self.grid = int(grid)
        self.radius = float(radius)
        self.height = float(height)
        self.max_hits = int(max_hits)
        self.eps = float(eps)
        self.offsets = cell_offsets(self.grid, self.radius)
        self.levels = ((np.arange(self.grid) + 0.5) / self.grid * self.height).astype(np.float32)
        self.top = np.float32(float(np.asarray(self.mesh.vertices)[:, 1].max()) + 1.0)
        self.layers = [VerticalCaster(m, threads=threads) for m in separate_touching_parts(self.mesh)]

    def column_crossings(self, origins_xz: np.ndarray, caster: VerticalCaster) -> tuple[np.ndarray, np.ndarray]:
        """All surface crossings under each column, top first.

        origins_xz: (R, 2) float32 world x, z. Returns (hit y (R, H) float32, NaN-padded; sign (R, H)
        int8: +1 entering a solid going down, −1 leaving, 0 padding).
        """
        r = len(origins_xz)
        origins = np.empty((r, 3), np.float32)
        origins[:, 0] = origins_xz[:, 0]
        origins[:, 1] = self.top
        origins[:, 2] = origins_xz[:, 1]
        hit_y = np.full((r, self.max_hits), np.nan, np.float32)
        sign = np.zeros((r, self.max_hits), np.int8)
        active = np.arange(r)
        for h in range(self.max_hits + 1):
            if len(active) == 0:
                return hit_y, sign
            if h == self.max_hits:
                raise ScemosError(f"occupancy: a column crosses more than max_hits={self.max_hits} surfaces; raise max_hits")
            dist, prim, ng_y = caster.cast(origins[active], dy=-1.0)
            hit = (dist < MISS_DISTANCE) & (prim >= 0)
            active, dist, ng_y = active[hit], dist[hit], ng_y[hit]
            y = origins[active, 1] - dist
            hit_y[active, h] = y
            sign[active, h] = np.where(ng_y > 0, 1, np.where(ng_y < 0, -1, 0))
            origins[active, 1] = y - self.eps
        return hit_y, sign

    def sample(self, xz: Any, yaw: Any) -> np.ndarray:
        """Occupancy (N, g, g, g) bool for roots xz (N, 2) metres and headings yaw (N,) radians."""
        xz, yaw = check_poses(xz, yaw)
        n, g = len(xz), self.grid
        x, z = body_frame_points(xz, yaw, self.offsets)
        cols = np.stack([x.reshape(-1), z.reshape(-1)], axis=1)
        occupied = np.zeros((len(cols), g), bool)
        for caster in self.layers:
            occupied |= self._layer_occupancy(cols, caster)
        return occupied.reshape(n, g, g, g)

    def _layer_occupancy(self, cols: np.ndarray, caster: VerticalCaster) -> np.ndarray:
        hit_y, sign = self.column_crossings(cols, caster)
        # Clamped winding just below each hit, walking down the column.
        winding = np.zeros(sign.shape, np.int16)
        w = np.zeros(len(cols), np.int16)
        for h in range(sign.shape[1]):
            w = np.maximum(0, w + sign[:, h])
            winding[:, h] = w
        # Hits above each voxel centre; the winding after the last of them is the voxel's state.
        above = (np.nan_to_num(hit_y, nan=-np.inf)[:, None, :] > self.levels[None, :, None]).sum(-1)
        padded = np.concatenate([np.zeros((len(cols), 1), np.int16), winding], axis=1)
        return np.take_along_axis(padded, above, axis=1) > 0

    def close(self) -> None:
        for caster in self.layers:
            caster.close()


def separate_touching_parts(mesh: trimesh.Trimesh, pad: float = 1e-3) -> list[trimesh.Trimesh]:
    """Connected parts of `mesh` grouped into layers whose parts' bounding boxes (padded by `pad`
    metres) never meet, one mesh per layer (greedy colouring, largest parts first)."""
    merged = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=False)
    merged.merge_vertices()
    parts = merged.split(only_watertight=False)
    if len(parts) <= 1:
        return [merged]
    lo = np.array([p.bounds[0] for p in parts]) - pad
    hi = np.array([p.bounds[1] for p in parts]) + pad
    meets = np.all((lo[:, None, :] <= hi[None, :, :]) & (lo[None, :, :] <= hi[:, None, :]), axis=-1)
    order = np.argsort([-len(p.faces) for p in parts], kind="stable")
    layer_of = np.full(len(parts), -1)
    for a in order:
        taken = set(layer_of[meets[a] & (layer_of >= 0)].tolist())
        layer_of[a] = next(k for k in range(len(parts)) if k not in taken)
    return [trimesh.util.concatenate([parts[i] for i in np.nonzero(layer_of == k)[0]])
            for k in range(layer_of.max() + 1)]
