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


def _heights(sampler: HeightMapSampler, xz: np.ndarray, ceiling_cut: float) -> np.ndarray:
    """(N, cells) heights of the disc around each spot; the sampler reads misses as 0.0, so cast
    directly and make a miss (outside the room) NaN, never floor."""
    hit = sampler.caster.cast(sampler.ray_origins(xz, np.zeros(len(xz))), dy=-1.0)[0].reshape(len(xz), -1)
    return np.where(hit < MISS_DISTANCE, ceiling_cut - hit, np.nan)


def place_start(scene: Any, xz, *, body_radius: float = 0.35, spacing: float = 0.1, tolerance: float = 0.03,
                ceiling_cut: float = 2.0) -> tuple[np.ndarray, str | None]:
    """(x, z) where a body fits, and None when the asked spot `xz` is one; else the nearest spot
    that is and a one-line message saying why and where it moved. ScemosError when none is free."""
    mesh = load_mesh(scene)
    xz = np.asarray(xz, np.float64).reshape(2)
    lo, hi = mesh.bounds[0], mesh.bounds[1]
    grid = np.stack(np.meshgrid(np.arange(lo[0] + spacing / 2, hi[0], spacing),
                                np.arange(lo[2] + spacing / 2, hi[2], spacing), indexing="ij"), -1).reshape(-1, 2)
    near = HeightMapSampler(mesh, grid=8, radius=body_radius, ceiling_cut=ceiling_cut)
    try:
        heights = _heights(near, np.concatenate([xz[None], grid]), ceiling_cut)
    finally:
        near.close()
    floor = floor_level(heights)
    flat = np.all(np.abs(heights - floor) <= tolerance, axis=1)
    if flat[0]:
        return xz, None
    if not flat[1:].any():
        raise ScemosError(f"--start: no flat floor spot of radius {body_radius} m in the scene")
    free = grid[flat[1:]]
    pick = free[np.argmin(np.linalg.norm(free - xz, axis=1))]
    return pick, (f"--start {xz[0]:g},{xz[1]:g} is {_why_blocked(scene, mesh, xz, heights[0])} (no {body_radius:g} m "
                  f"disc of flat floor there); starting at the nearest free spot {pick[0]:.2f},{pick[1]:.2f} instead")


def _why_blocked(scene: Any, mesh, xz: np.ndarray, disc: np.ndarray) -> str:
    lo, hi = mesh.bounds[0][[0, 2]], mesh.bounds[1][[0, 2]]
    if not np.all((xz >= lo) & (xz <= hi)) or np.isnan(disc).all():
        return "outside the room"
    for o in getattr(scene, "objects", ()):  # a dataset scene names its objects
        if all(o.bbox_min[i] <= v <= o.bbox_max[i] for i, v in ((0, xz[0]), (2, xz[1]))):
            return f"inside the {o.name}"
    return "in or against a wall or an object"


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
    near = HeightMapSampler(mesh, grid=8, radius=body_radius, ceiling_cut=ceiling_cut)
    wide = HeightMapSampler(mesh, grid=16, radius=clearance_radius, ceiling_cut=ceiling_cut)
    try:
        near_h = _heights(near, cand, ceiling_cut)
        floor = floor_level(near_h)
        flat = np.all(np.abs(near_h - floor) <= tolerance, axis=1)  # NaN (a miss) is never flat
        if not flat.any():
            raise ScemosError(f"free start: no flat floor spot of radius {body_radius} m in the scene")
        wide_h = _heights(wide, cand[flat], ceiling_cut)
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
