"""A free start spot in an arbitrary scene mesh, found by height-map sampling.

A candidate root (x, z) on a regular floor-plane grid is free when a disc of `body_radius` around it
is flat floor: every ray hits (inside the room), and every height is within `tolerance` of the floor
level (the most common lowest surface). Among free spots the one farthest from anything that is not
floor (its clearance, from a wider map) wins; ties go to a seeded random pick. The default heading
faces the centre of the free area.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from scemos_jax.errors import ScemosError
from scemos_jax.scene.heightmap import HeightMapSampler
from scemos_jax.scene.mesh_io import load_mesh
from scemos_jax.scene.raycast import MISS_DISTANCE


def floor_level(heights: np.ndarray) -> float:
    """The floor's y: the most common value among the lowest 20 % of hit heights (1 cm bins)."""
    h = heights[np.isfinite(heights)]
    if h.size == 0:
        raise ScemosError("free start: no floor found (no ray hit the scene)")
    low = h[h <= np.quantile(h, 0.2)]
    bins = np.round(low, 2)
    values, counts = np.unique(bins, return_counts=True)
    return float(values[np.argmax(counts)])


def free_start(scene: Any, *, seed: int = 0, body_radius: float = 0.35, clearance_radius: float = 1.0,
               spacing: float = 0.25, tolerance: float = 0.03, ceiling_cut: float = 2.0) -> tuple[np.ndarray, float]:
    """((x, z) metres (2,), yaw radians) of a free start in `scene` (trimesh, dataset Scene or path)."""
    mesh = load_mesh(scene)
    lo, hi = mesh.bounds[0], mesh.bounds[1]
    xs = np.arange(lo[0] + spacing / 2, hi[0], spacing)
    zs = np.arange(lo[2] + spacing / 2, hi[2], spacing)
    if len(xs) == 0 or len(zs) == 0:
        raise ScemosError(f"free start: the scene's footprint {hi[[0, 2]] - lo[[0, 2]]} m is too small")
    cand = np.stack(np.meshgrid(xs, zs, indexing="ij"), -1).reshape(-1, 2)
    yaw0 = np.zeros(len(cand))
    # The sampler reads misses as 0.0; cast directly so a miss (outside the room) is NaN, never floor.
    near = HeightMapSampler(mesh, grid=8, radius=body_radius, ceiling_cut=ceiling_cut)
    wide = HeightMapSampler(mesh, grid=16, radius=clearance_radius, ceiling_cut=ceiling_cut)
    try:
        hit_near = near.caster.cast(near.ray_origins(cand, yaw0), dy=-1.0)[0].reshape(len(cand), -1)
        near_h = np.where(hit_near < MISS_DISTANCE, ceiling_cut - hit_near, np.nan)
        floor = floor_level(near_h)
        flat = np.all(np.abs(near_h - floor) <= tolerance, axis=1)  # NaN (a miss) is never flat
        if not flat.any():
            raise ScemosError(f"free start: no flat floor spot of radius {body_radius} m in the scene")
        hit_wide = wide.caster.cast(wide.ray_origins(cand[flat], yaw0[flat]), dy=-1.0)[0]
        wide_h = np.where(hit_wide < MISS_DISTANCE, ceiling_cut - hit_wide, np.nan).reshape(int(flat.sum()), -1)
    finally:
        near.close()
        wide.close()
    offsets = wide.sample_points(np.zeros((1, 2)), np.zeros(1))[0].reshape(-1, 2)
    dist = np.linalg.norm(offsets, axis=1)
    blocked = ~(np.abs(wide_h - floor) <= tolerance)
    clearance = np.where(blocked, dist[None], clearance_radius).min(axis=1)
    free = cand[flat]
    best = np.flatnonzero(clearance >= clearance.max() - 1e-9)
    pick = free[best[np.random.default_rng(seed).integers(len(best))]]
    centre = free.mean(axis=0)
    d = centre - pick
    yaw = float(np.arctan2(d[0], d[1])) if np.linalg.norm(d) > 1e-6 else 0.0
    return pick.astype(np.float64), yaw
