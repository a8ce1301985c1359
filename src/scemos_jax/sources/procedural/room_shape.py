"""Room outlines (rectangles and L-shapes, axis-aligned) and the thin wall boxes around them."""

from __future__ import annotations

import math

import numpy as np

from .room_box import Box
from .room_geometry import points_in_polygon, signed_area_xz

WALL_THICKNESS = 0.10   # m
SIDE_RANGE = (4.0, 9.0)  # m, bounding-box side lengths


def counter_clockwise_from_above(poly: np.ndarray) -> np.ndarray:
    """Reorder so the outline runs counter-clockwise seen from above (negative shoelace in x, z)."""
    return poly if signed_area_xz(poly) < 0 else poly[::-1].copy()


def make_outline(rng: np.random.Generator) -> tuple[str, np.ndarray, dict]:
    """Sample a room outline -> (shape name, (K, 2) x, z corners in metres, JSON-able parameters).

    The bounding box spans [0, W] x [0, D]. An L-shape cuts a corner rectangle of a x b out of it,
    leaving both arms at least 2.4 m wide.
    """
    w, d = (round(float(rng.uniform(*SIDE_RANGE)), 2) for _ in range(2))
    if min(w, d) >= 5.0 and rng.random() < 0.45:
        a = round(float(rng.uniform(0.30, min(0.55, 1 - 2.4 / w)) * w), 2)
        b = round(float(rng.uniform(0.30, min(0.55, 1 - 2.4 / d)) * d), 2)
        corner = int(rng.integers(4))
        poly = np.array([[0, 0], [0, d], [w - a, d], [w - a, d - b], [w, d - b], [w, 0]], np.float64)
        if corner & 1:
            poly[:, 0] = w - poly[:, 0]       # mirror the notch to the other x side
        if corner & 2:
            poly[:, 1] = d - poly[:, 1]       # and/or to the other z side
        return "L", counter_clockwise_from_above(poly), {"width": w, "depth": d, "notch": [a, b], "notch_corner": corner}
    poly = np.array([[0, 0], [0, d], [w, d], [w, 0]], np.float64)
    return "rectangle", counter_clockwise_from_above(poly), {"width": w, "depth": d}


def inward_normal(poly: np.ndarray, k: int) -> np.ndarray:
    """Unit (2,) normal of edge k (corner k -> k+1) pointing into the room."""
    p, q = poly[k], poly[(k + 1) % len(poly)]
    e = (q - p) / np.linalg.norm(q - p)
    n = np.array([-e[1], e[0]])
    probe = (0.5 * (p + q) + 1e-3 * n)[None]
    return n if points_in_polygon(probe, poly)[0] else -n


def _is_convex(poly: np.ndarray, k: int) -> bool:
    a, b, c = poly[k - 1], poly[k], poly[(k + 1) % len(poly)]
    cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
    return cross * np.sign(signed_area_xz(poly)) > 0


def wall_boxes(poly: np.ndarray, height: float, thickness: float = WALL_THICKNESS) -> list[Box]:
    """One box per edge, just outside the outline, closing every corner without overlapping its neighbours."""
    boxes = []
    n_pts = len(poly)
    for k in range(n_pts):
        p, q = poly[k], poly[(k + 1) % n_pts]
        length = float(np.linalg.norm(q - p))
        e = (q - p) / length
        n_out = -inward_normal(poly, k)
        # Close each convex corner with the wall that ends there; at a reflex corner the wall that
        # starts there gives way, so no two wall slabs overlap.
        ext0 = 0.0 if _is_convex(poly, k) else -thickness
        ext1 = thickness if _is_convex(poly, (k + 1) % n_pts) else 0.0
        mid = 0.5 * (p + q) + e * (ext1 - ext0) / 2 + n_out * thickness / 2
        yaw = math.atan2(-e[1], e[0])     # the box's local x (its left, (cos, -sin)) runs along the edge
        boxes.append(Box(np.array([mid[0], height / 2, mid[1]]),
                         np.array([(length + ext0 + ext1) / 2, height / 2, thickness / 2]), yaw, -1))
    return boxes
