"""Scene sensing for a batch of motions in (possibly) different scenes.

`BatchHeightMaps` samples the maps of all B roots with one Embree call: the distinct scenes are laid
side by side on a floor-plane grid (each shifted in x, z only, so heights are unchanged) in one
ray-casting scene; a cell whose centre lies outside its own scene's footprint is set to 0.0 (a miss),
which is exactly what the scene alone would give there, so a ray can never hit a neighbour.
`BevRenderers` keeps one BEV renderer (the configured view) per scene.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import trimesh

from scemos_jax.errors import ScemosError
from scemos_jax.scene.heightmap import HeightMapSampler, body_frame_points, check_poses
from scemos_jax.scene.mesh_io import load_mesh

TILE_MARGIN = 4.0  # metres of empty floor plane between tiled scenes (more than a map's radius)


class BatchHeightMaps:
    """Height maps (B, g, g) for B roots, root b in scene `scene_of[b]`.

    meshes: the distinct scene meshes (trimesh, Scene or path); scene_of: (B,) index into meshes.
    """

    def __init__(self, meshes: Sequence[Any], scene_of: Sequence[int], grid: int, radius: float,
                 ceiling_cut: float):
        self.meshes = [load_mesh(m) for m in meshes]
        self.scene_of = np.asarray(scene_of, np.int64)
        if self.scene_of.ndim != 1 or (self.scene_of < 0).any() or (self.scene_of >= len(self.meshes)).any():
            raise ScemosError(f"scene_of must index the {len(self.meshes)} meshes, got {self.scene_of.tolist()}")
        self.grid, self.radius, self.ceiling_cut = int(grid), float(radius), float(ceiling_cut)
        lo = np.stack([m.bounds[0][[0, 2]] for m in self.meshes])  # (S, 2) x, z footprint
        hi = np.stack([m.bounds[1][[0, 2]] for m in self.meshes])
        self.footprint_lo, self.footprint_hi = lo, hi
        if len(self.meshes) == 1:
            self.shift = np.zeros((1, 2))
            combined = self.meshes[0]
        else:
            # Tiles on a square grid, each wide enough for the largest scene plus the margin.
            cols = int(np.ceil(np.sqrt(len(self.meshes))))
            step = float((hi - lo).max()) + TILE_MARGIN
            idx = np.arange(len(self.meshes))
            corner = np.stack([idx % cols, idx // cols], axis=1) * step
            self.shift = corner - lo
            parts = []
            for mesh, (dx, dz) in zip(self.meshes, self.shift):
                moved = trimesh.Trimesh(mesh.vertices + np.array([dx, 0.0, dz]), mesh.faces, process=False)
                parts.append(moved)
            combined = trimesh.util.concatenate(parts)
        self.sampler = HeightMapSampler(combined, self.grid, self.radius, self.ceiling_cut)

    def sample(self, xz: Any, yaw: Any) -> np.ndarray:
        """(B, g, g) float32 metres at roots xz (B, 2) with headings yaw (B,) radians."""
        xz, yaw = check_poses(xz, yaw)
        if len(xz) != len(self.scene_of):
            raise ScemosError(f"expected {len(self.scene_of)} roots, got {len(xz)}")
        if len(self.meshes) == 1:
            return self.sampler.sample(xz, yaw)
        shift = self.shift[self.scene_of]
        maps = self.sampler.sample(xz + shift, yaw)
        x, z = body_frame_points(xz, yaw, self.sampler.offsets)  # cell centres in each scene's own frame
        lo, hi = self.footprint_lo[self.scene_of], self.footprint_hi[self.scene_of]
        inside = ((x >= lo[:, 0, None, None]) & (x <= hi[:, 0, None, None]) &
                  (z >= lo[:, 1, None, None]) & (z <= hi[:, 1, None, None]))
        return np.where(inside, maps, np.float32(0.0)).astype(np.float32)

    @property
    def offsets(self) -> np.ndarray:
        """(g,) cell-centre offsets of the maps, metres (heightmap.cell_offsets)."""
        return self.sampler.offsets

    def close(self) -> None:
        self.sampler.close()


class BevRenderers:
    """One BEV renderer of `view` ("corner" | "overhead", extent: the overhead side in metres) per
    distinct scene, built on first use."""

    def __init__(self, scenes: Sequence[Any], size: int, ceiling_cut: float, view: str = "corner",
                 extent: float | None = None):
        self.scenes, self.size, self.ceiling_cut = list(scenes), int(size), float(ceiling_cut)
        self.view, self.extent = str(view), extent
        self._renderers: dict[int, Any] = {}

    def render(self, scene_index: int, xz: Any, yaw: float, seed: int = 0) -> np.ndarray:
        """uint8 (S, S, 3) BEV of scene `scene_index` for root xz (2,) with heading yaw (radians)."""
        from scemos_jax.scene.bev import make_bev_renderer

        if scene_index not in self._renderers:
            self._renderers[scene_index] = make_bev_renderer(self.scenes[scene_index], self.view, size=self.size,
                                                             ceiling_cut=self.ceiling_cut, extent=self.extent)
        return self._renderers[scene_index].render(np.asarray(xz, np.float64), float(yaw), seed=seed)
