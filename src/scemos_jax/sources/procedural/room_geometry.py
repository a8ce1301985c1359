"""2D geometry seen from above (x, z): polygons, rectangle overlap, ear-clipping triangulation."""

from __future__ import annotations

import numpy as np


def signed_area_xz(poly: np.ndarray) -> float:
    """Shoelace sum 0.5 * sum(x_i z_{i+1} - x_{i+1} z_i) of a (K, 2) x, z polygon.

    Negative means counter-clockwise seen from above (+y towards the eye: +x right, +z down the screen).
    """
    x, z = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(z, -1) - np.roll(x, -1) * z))


def points_in_polygon(xz: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd test: (N, 2) points inside the (K, 2) polygon -> (N,) bool."""
    x, z = xz[:, 0:1], xz[:, 1:2]
    x0, z0 = poly[:, 0][None], poly[:, 1][None]
    x1, z1 = np.roll(poly[:, 0], -1)[None], np.roll(poly[:, 1], -1)[None]
    crosses = (z0 > z) != (z1 > z)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = x0 + (z - z0) * (x1 - x0) / (z1 - z0)
    return (np.sum(crosses & (x < x_at), axis=1) % 2) == 1


def rects_overlap(a: np.ndarray, b: np.ndarray, eps: float = 1e-9) -> bool:
    """Separating-axis test of two convex (4, 2) quads; touching edges do not count as overlap."""
    if (a.max(0) <= b.min(0) + eps).any() or (b.max(0) <= a.min(0) + eps).any():
        return False  # bounding boxes apart: the common case, decided without the axes
    edges = np.concatenate([np.roll(a, -1, axis=0) - a, np.roll(b, -1, axis=0) - b])
    normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    pa, pb = a @ normals.T, b @ normals.T            # (4, 8) projections on every candidate axis
    separated = (pa.max(0) <= pb.min(0) + eps) | (pb.max(0) <= pa.min(0) + eps)
    return not bool(separated.any())


def rect_quad(center_xz, half_wd, yaw: float) -> np.ndarray:
    """(4, 2) corners of a rectangle: half width along left = (cos, -sin), half depth along forward = (sin, cos)."""
    c, s = np.cos(yaw), np.sin(yaw)
    left = np.array([c, -s]) * half_wd[0]
    fwd = np.array([s, c]) * half_wd[1]
    p = np.asarray(center_xz, np.float64)
    return np.stack([p - left - fwd, p + left - fwd, p + left + fwd, p - left + fwd])


def triangulate_polygon(poly: np.ndarray) -> np.ndarray:
    """Ear clipping of a simple (K, 2) polygon -> (K-2, 3) vertex indices, each triangle with the polygon's winding."""
    k = len(poly)
    orient = np.sign(signed_area_xz(poly))
    idx = list(range(k))
    tris = []
    guard = 0
    while len(idx) > 3 and guard < 10 * k * k:
        guard += 1
        n = len(idx)
        for t in range(n):
            i0, i1, i2 = idx[(t - 1) % n], idx[t], idx[(t + 1) % n]
            a, b, c = poly[i0], poly[i1], poly[i2]
            cross = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
            if cross * orient <= 1e-12:
                continue  # reflex or degenerate corner: not an ear
            others = [poly[j] for j in idx if j not in (i0, i1, i2)]
            if others and _any_in_triangle(np.array(others), a, b, c, orient):
                continue
            tris.append((i0, i1, i2))
            idx.pop(t)
            break
    tris.append(tuple(idx))
    return np.array(tris, np.int64)


def _any_in_triangle(p: np.ndarray, a, b, c, orient: float) -> bool:
    def side(u, v):
        return ((v[0] - u[0]) * (p[:, 1] - u[1]) - (v[1] - u[1]) * (p[:, 0] - u[0])) * orient
    return bool(np.any((side(a, b) >= -1e-12) & (side(b, c) >= -1e-12) & (side(c, a) >= -1e-12)))
