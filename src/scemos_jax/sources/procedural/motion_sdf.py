"""A fast signed distance to a room's boxes for body-sized point sets, exact below a cutoff.

Points arrive in time order (frames of a motion), so consecutive blocks are spatially compact;
each block is tested only against the boxes whose bounds come within `cutoff` of it. Distances
at or above `cutoff` are reported as `cutoff` (the checks only need distances near the body).
"""

from __future__ import annotations

import numpy as np

from scemos_jax.sources.procedural.room_box import box_sdf, stack_boxes


class CulledSdf:
    """Callable (N, 3) -> (N,) metres: min(signed distance to `boxes`, cutoff)."""

    def __init__(self, boxes, cutoff: float = 0.3, block: int = 1024):
        self.c, self.h, self.y = stack_boxes(list(boxes))
        corners = np.concatenate([b.corners()[None] for b in boxes]) if boxes else np.zeros((0, 8, 3))
        self.lo, self.hi = corners.min(axis=1), corners.max(axis=1)
        self.cutoff, self.block = float(cutoff), int(block)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, np.float64).reshape(-1, 3)
        out = np.full(len(p), self.cutoff)
        for s in range(0, len(p), self.block):
            q = p[s:s + self.block]
            lo, hi = q.min(0) - self.cutoff, q.max(0) + self.cutoff
            near = np.all((self.hi >= lo) & (self.lo <= hi), axis=1)
            if near.any():
                d = box_sdf(q, self.c[near], self.h[near], self.y[near]).min(axis=1)
                out[s:s + self.block] = np.minimum(d, self.cutoff)
        return out
