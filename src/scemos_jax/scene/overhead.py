"""The overhead BEV: a start-centred, heading-up orthographic view of a scene's top surfaces, cast with Embree.

Framing: a square of `extent` × `extent` metres centred on the start, the body facing up the image
(row 0 is ahead, the last row behind; column 0 is the body's left, the last column its right, as seen
from above). So the position and heading are the image's own axes: no marker is drawn, and turning
the body by 90° or 180° turns the image by the same angle (pixel centres map onto pixel centres).
A fixed metric extent keeps one scale for every room (a pixel is extent/size metres), which a
convolutional encoder needs to read distances.

Content: geometry above `ceiling_cut` is removed as for the corner view (`bev.clip_below`); one
vertical ray per sample goes down from above the clipped scene. A sample shows the face colour of
its first hit shaded by the hit's height, RGB = colour × (SHADE_FLOOR + (1 − SHADE_FLOOR)·h/cut),
so a seat, a table top and a wall of the same colour differ. A ray whose first hit faces down has
entered a solid through its cut-away top (a wall taller than the cut): it shows that solid at the
cut height. Nothing hit (outside the room) is black. Samples sit at the centres of a √spp × √spp
grid in each pixel and are averaged: no random numbers, the same pixels on every machine.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import trimesh

from scemos_jax.errors import ScemosError
from scemos_jax.scene.face_colors import scene_face_colors
from scemos_jax.scene.mesh_io import load_mesh
from scemos_jax.scene.raycast import MISS_DISTANCE, VerticalCaster

DEFAULT_EXTENT = 8.0  # metres, the image's side
SHADE_FLOOR = 0.55    # brightness of a surface at floor height (1.0 at the ceiling cut)
RAY_START_LIFT = 0.05  # metres above the highest kept vertex


def sample_offsets(size: int, extent: float, spp: int) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame (ahead, left) offsets in metres of every sample, each (size, size, k, k) float64 with
    k = √spp: [row, column, sub-row, sub-column], row 0 ahead, column 0 on the body's left."""
    k = int(round(np.sqrt(spp)))
    n = int(size) * k
    centres = ((np.arange(n) + 0.5) / n * 2.0 - 1.0) * (extent / 2.0)  # increasing, symmetric about 0
    ahead = np.broadcast_to(-centres[:, None], (n, n))
    left = np.broadcast_to(-centres[None, :], (n, n))
    # A pixel's k × k samples side by side, so averaging them is a sum over contiguous rows.
    return tuple(a.reshape(size, k, size, k).transpose(0, 2, 1, 3).copy() for a in (ahead, left))


class OverheadRenderer:
    """Prepares one scene once and renders overhead BEVs for many starts.

    scene: a trimesh with face colours, a dataset Scene (`.mesh`, `.objects`), or a mesh path.
    size: image side in pixels. ceiling_cut: metres. extent: the image's side in metres.
    spp: samples per pixel, a perfect square.
    """

    def __init__(self, scene: Any, size: int = 64, ceiling_cut: float = 2.0, extent: float = DEFAULT_EXTENT,
                 spp: int = 4):
        from scemos_jax.scene.bev import clip_below

        if int(size) < 8:
            raise ScemosError(f"BEV size must be at least 8 pixels, got {size}")
        if int(spp) < 1 or round(np.sqrt(int(spp))) ** 2 != int(spp):
            raise ScemosError(f"BEV spp must be a perfect square (1, 4, 9, 16, ...: a grid of samples per pixel), got {spp}")
        if not (np.isfinite(extent) and extent > 0):
            raise ScemosError(f"data.bev_extent must be a positive number of metres, got {extent}")
        self.size, self.ceiling_cut, self.extent, self.spp = int(size), float(ceiling_cut), float(extent), int(spp)
        mesh = load_mesh(scene)
        colors = scene_face_colors(scene, mesh)
        tri, kept = clip_below(mesh.vertices, mesh.faces, self.ceiling_cut)
        if len(tri) == 0:
            raise ScemosError(f"BEV: no scene geometry below the ceiling cut ({self.ceiling_cut} m)")
        self._colors = np.concatenate([colors[kept], np.zeros((1, 3))]).astype(np.float32)  # last row: a miss
        flat = trimesh.Trimesh(tri.reshape(-1, 3), np.arange(3 * len(tri)).reshape(-1, 3), process=False)
        self._caster = VerticalCaster(flat, threads=1)
        self._top = float(tri[..., 1].max()) + RAY_START_LIFT
        ahead, left = sample_offsets(self.size, self.extent, self.spp)
        self._ahead, self._left = ahead.reshape(-1).astype(np.float32), left.reshape(-1).astype(np.float32)

    def render(self, start_xz: Any, start_yaw: float, seed: int = 0) -> np.ndarray:
        """RGB image (size, size, 3) uint8 for a start at world (x, z) metres with heading start_yaw radians.
        `seed` decides nothing (no random numbers); it keeps the corner renderer's signature."""
        start = np.asarray(start_xz, np.float64).reshape(-1)
        if start.shape != (2,) or not np.isfinite(start).all() or not np.isfinite(start_yaw):
            raise ScemosError(f"BEV start must be a finite (x, z) and yaw, got {start_xz!r}, {start_yaw!r}")
        s, c = np.float32(np.sin(float(start_yaw))), np.float32(np.cos(float(start_yaw)))
        # root + ahead·(sin θ, cos θ) + left·(cos θ, −sin θ), as the height maps' body frame.
        origins = np.empty((self._ahead.size, 3), np.float32)
        origins[:, 0] = np.float32(start[0]) + self._ahead * s + self._left * c
        origins[:, 1] = self._top
        origins[:, 2] = np.float32(start[1]) + self._ahead * c - self._left * s
        dist, prim, ng_y = self._caster.cast(origins, dy=-1.0)
        hit = dist < MISS_DISTANCE
        # A down-facing first hit: the ray is inside a solid cut at the ceiling, seen at the cut.
        height = np.where(ng_y < 0, np.float32(self.ceiling_cut), np.float32(self._top) - dist)
        shade = np.float32(SHADE_FLOOR) + np.float32(1.0 - SHADE_FLOOR) * np.clip(height / np.float32(self.ceiling_cut), 0, 1)
        rgb = self._colors[np.where(hit, prim, len(self._colors) - 1)] * shade[:, None]  # a miss reads the black row
        pixels = rgb.reshape(self.size * self.size, self.spp, 3).sum(axis=1) * np.float32(255.0 / self.spp)
        return np.clip(np.round(pixels), 0, 255).astype(np.uint8).reshape(self.size, self.size, 3)

    def close(self) -> None:
        self._caster.close()
