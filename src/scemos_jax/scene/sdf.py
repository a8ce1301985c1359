"""A signed distance field of a whole scene on a voxel occupancy grid (the penetration metric, and
the scene projection of generated motion at a coarser voxel).

Occupancy: voxel centres on a regular grid of `voxel` metres over the scene's footprint (plus a
margin) and heights y ∈ [y_min, y_max]; a centre is solid by the crossing-count inside test of
`scene.occupancy` (vertical rays through every surface, clamped winding, touching parts on separate
layers), so every solid of the scene counts — furniture, walls, the floor slab below y = 0.

Outside the room: a column of the grid with no solid voxel at all has no floor under it (beyond
the walls, in the margin), so a pelvis over it is outside the room. With `closed=True` the columns
that cross no surface of the mesh at all are made solid at every level before the distances are
taken (surfaces rather than solid voxels, so that a floor thinner than a voxel keeps its room
open): a wall then has an inside and an outside (the room is the only free space), so a leg that
went through a thin wall reads a gradient back into the room instead of two that cancel in the
wall's middle.

Distance: scipy's exact Euclidean distance transform in both directions. For a free voxel, d_out
is the distance to the nearest solid voxel centre; for a solid one, d_in the distance to the
nearest free centre. The surface is taken halfway between a solid and a free centre, so
sdf = d_out − voxel/2 outside and −(d_in − voxel/2) inside (metres, negative inside). Points are
read by trilinear interpolation; points outside the grid read its nearest cell.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.ndimage

from scemos_jax.errors import ScemosError
from scemos_jax.scene.mesh_io import load_mesh
from scemos_jax.scene.occupancy import OccupancySampler

DEFAULT_VOXEL = 0.02     # metres (TRUMANS ships 2 cm occupancy)
DEFAULT_MARGIN = 0.3     # metres of free space kept around the scene's footprint
DEFAULT_Y_RANGE = (-0.3, 2.4)  # metres: the floor slab and everything within 0.1 m of a body (head < 2.3 m)
COLUMN_CHUNK = 8192      # columns per winding evaluation (bounds the (R, ny, hits) temporary)
MAX_VOXELS = 200_000_000


def column_occupancy(sampler: OccupancySampler, cols_xz: np.ndarray, levels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((R, ny) bool: is the point (x, level, z) inside a solid, (R,) bool: does the column cross
    any surface at all) for columns (R, 2) and levels (ny,)."""
    out = np.zeros((len(cols_xz), len(levels)), bool)
    surfaced = np.zeros(len(cols_xz), bool)
    for caster in sampler.layers:
        hit_y, sign = sampler.column_crossings(cols_xz.astype(np.float32), caster)
        surfaced |= ~np.isnan(hit_y).all(axis=1)
        used = int((~np.isnan(hit_y)).sum(axis=1).max(initial=0))  # hits are packed top first
        hit_y, sign = hit_y[:, :used], sign[:, :used]
        winding = np.zeros(sign.shape, np.int16)
        w = np.zeros(len(cols_xz), np.int16)
        for h in range(sign.shape[1]):  # walking down: +1 entering a solid, -1 leaving, clamped at 0
            w = np.maximum(0, w + sign[:, h])
            winding[:, h] = w
        padded = np.concatenate([np.zeros((len(cols_xz), 1), np.int16), winding], axis=1)
        ys = np.nan_to_num(hit_y, nan=-np.inf)
        for r0 in range(0, len(cols_xz), COLUMN_CHUNK):
            sl = slice(r0, r0 + COLUMN_CHUNK)
            above = (ys[sl, None, :] > levels[None, :, None]).sum(-1)  # hits above each level
            out[sl] |= np.take_along_axis(padded[sl], above, axis=1) > 0
    return out, surfaced


class VoxelSDF:
    """Signed distance (metres) of a scene. mesh: anything `load_mesh` accepts.

    Grid: x, z from the mesh bounds ± margin, y over y_range, `voxel` metres per cell; `occupied`
    (nx, ny, nz) bool, `sdf` (nx, ny, nz) float32, `origin` the centre of cell (0, 0, 0).
    """

    def __init__(self, mesh: Any, voxel: float = DEFAULT_VOXEL, margin: float = DEFAULT_MARGIN,
                 y_range: tuple = DEFAULT_Y_RANGE, closed: bool = False):
        if not voxel > 0:
            raise ScemosError(f"voxel size must be positive, got {voxel}")
        tm = load_mesh(mesh)
        lo, hi = np.asarray(tm.bounds[0], np.float64), np.asarray(tm.bounds[1], np.float64)
        self.voxel = float(voxel)
        x0, z0 = lo[0] - margin, lo[2] - margin
        nx = max(1, math.ceil((hi[0] + margin - x0) / voxel))
        nz = max(1, math.ceil((hi[2] + margin - z0) / voxel))
        ny = max(1, math.ceil((y_range[1] - y_range[0]) / voxel))
        if nx * ny * nz > MAX_VOXELS:
            raise ScemosError(f"scene grid of {nx}x{ny}x{nz} voxels at {voxel} m is too large; use a coarser voxel")
        self.origin = np.array([x0 + voxel / 2, y_range[0] + voxel / 2, z0 + voxel / 2])
        xs = self.origin[0] + voxel * np.arange(nx)
        ys = (self.origin[1] + voxel * np.arange(ny)).astype(np.float32)
        zs = self.origin[2] + voxel * np.arange(nz)
        cols = np.stack(np.meshgrid(xs, zs, indexing="ij"), -1).reshape(-1, 2)
        sampler = OccupancySampler(tm, grid=1, radius=1.0, height=1.0, max_hits=64)
        try:
            occ, surfaced = column_occupancy(sampler, cols, ys)  # (nx*nz, ny), (nx*nz,)
        finally:
            sampler.close()
        self.occupied = occ.reshape(nx, nz, ny).transpose(0, 2, 1)
        self.grounded = self.occupied.any(axis=1)  # (nx, nz): a solid (floor, furniture, wall) in the column
        if closed:  # by surfaces, not solids: a floor thinner than a voxel (or a bare plane) still counts
            self.occupied |= ~surfaced.reshape(nx, nz)[:, None, :]
        self.sdf = signed_distance(self.occupied, self.voxel)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Signed distances (N,) metres of world points (N, 3)."""
        p = np.asarray(points, np.float64).reshape(-1, 3)
        idx = ((p - self.origin) / self.voxel).T
        return scipy.ndimage.map_coordinates(self.sdf, idx, order=1, mode="nearest").astype(np.float64)

    def surface_below(self, points: np.ndarray) -> np.ndarray:
        """(N,) y metres of the top of the highest solid voxel at or below each point (N, 3) in its
        column; -inf where the column has none below it, or off the grid."""
        if not hasattr(self, "_top_index"):  # per cell: the highest solid index at or below it (-1: none)
            iy = np.arange(self.occupied.shape[1], dtype=np.int16)[None, :, None]
            self._top_index = np.maximum.accumulate(np.where(self.occupied, iy, np.int16(-1)), axis=1)
        p = np.asarray(points, np.float64).reshape(-1, 3)
        idx = np.floor((p - self.origin) / self.voxel + 0.5).astype(np.int64)
        shape = np.array(self.occupied.shape)
        on_grid = ((idx >= 0) & (idx < shape)).all(axis=1)
        top = np.full(len(p), -1, np.int64)
        top[on_grid] = self._top_index[idx[on_grid, 0], idx[on_grid, 1], idx[on_grid, 2]]
        return np.where(top >= 0, self.origin[1] + self.voxel * (top + 0.5), -np.inf)

    def outside(self, xz: np.ndarray) -> np.ndarray:
        """(N,) bool: points xz (N, 2) outside the room: no solid anywhere in their column (no floor
        under them), or off the grid."""
        xz = np.asarray(xz, np.float64).reshape(-1, 2)
        idx = np.rint((xz - self.origin[[0, 2]]) / self.voxel).astype(np.int64)
        shape = np.array(self.grounded.shape)
        on_grid = ((idx >= 0) & (idx < shape)).all(axis=1)
        out = np.ones(len(xz), bool)
        out[on_grid] = ~self.grounded[idx[on_grid, 0], idx[on_grid, 1]]
        return out


def signed_distance(occupied: np.ndarray, voxel: float) -> np.ndarray:
    """(…) float32 metres from a bool grid: d_out − v/2 in free cells, −(d_in − v/2) in solid ones."""
    if occupied.all() or not occupied.any():  # no surface: distances are unbounded; say so with ±inf-like
        big = np.float32(1e3)
        return np.full(occupied.shape, -big if occupied.all() else big, np.float32)
    d_out = scipy.ndimage.distance_transform_edt(~occupied, sampling=voxel)
    d_in = scipy.ndimage.distance_transform_edt(occupied, sampling=voxel)
    half = voxel / 2.0
    return np.where(occupied, -(d_in - half), d_out - half).astype(np.float32)
