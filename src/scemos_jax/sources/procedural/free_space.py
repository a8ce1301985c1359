"""Where a standing body can be: a floor grid of cells whose centre is at least `clearance` from every solid."""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import ndimage

from .room_box import footprint_sdf
from .room_geometry import points_in_polygon

CELL = 0.05          # m
CLEARANCE = 0.30     # m, radius of the vertical cylinder of a standing body


@dataclasses.dataclass
class FreeSpaceGrid:
    """free[i, j] is True where a vertical cylinder of radius `clearance` around the cell centre
    (x0 + (i + 0.5) cell, z0 + (j + 0.5) cell) is inside the floor polygon and touches no solid.

    Every solid counts by its footprint seen from above (a standing body is taller than any piece),
    so the test is 2D: distance from the centre to every box footprint >= clearance.
    """

    cell: float
    origin: tuple          # (x0, z0) metres, the corner of cell (0, 0)
    free: np.ndarray       # (nx, nz) bool
    clearance: float = CLEARANCE

    @property
    def shape(self) -> tuple:
        return self.free.shape

    def to_cell(self, xz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) x, z metres -> (i, j) int arrays (may lie outside the grid)."""
        xz = np.asarray(xz, np.float64).reshape(-1, 2)
        i = np.floor((xz[:, 0] - self.origin[0]) / self.cell).astype(np.int64)
        j = np.floor((xz[:, 1] - self.origin[1]) / self.cell).astype(np.int64)
        return i, j

    def to_world(self, ij) -> np.ndarray:
        """(N, 2) integer cells -> (N, 2) x, z of their centres."""
        ij = np.asarray(ij, np.float64).reshape(-1, 2)
        return np.asarray(self.origin, np.float64) + (ij + 0.5) * self.cell

    def is_free(self, xz: np.ndarray) -> np.ndarray:
        """(N, 2) x, z -> (N,) bool; False outside the grid."""
        i, j = self.to_cell(xz)
        nx, nz = self.free.shape
        ok = (i >= 0) & (i < nx) & (j >= 0) & (j < nz)
        out = np.zeros(len(i), bool)
        out[ok] = self.free[i[ok], j[ok]]
        return out

    def components(self) -> tuple[np.ndarray, int]:
        """4-connected labels (nx, nz) int (0 = not free) and the label of the largest component (0 if none)."""
        labels, n = ndimage.label(self.free)
        if n == 0:
            return labels, 0
        counts = np.bincount(labels.ravel())[1:]
        return labels, int(np.argmax(counts)) + 1

    def main_component(self) -> np.ndarray:
        """(nx, nz) bool: the largest connected free region, where walking paths are planned."""
        labels, best = self.components()
        return labels == best if best else np.zeros_like(self.free)

    def to_json(self) -> dict:
        return {"cell": self.cell, "origin": list(self.origin), "shape": list(self.free.shape),
                "clearance": self.clearance}


class ClearanceField:
    """Distance (m) from every cell centre of a room's grid to the nearest solid footprint, updated box by box.

    Cells outside the floor polygon hold -inf, so they are never free.
    """

    def __init__(self, polygon: np.ndarray, cell: float = CELL, clearance: float = CLEARANCE):
        lo = polygon.min(axis=0)
        hi = polygon.max(axis=0)
        self.cell, self.clearance = cell, clearance
        self.origin = (float(lo[0]), float(lo[1]))
        nx, nz = (int(np.ceil((hi[k] - lo[k]) / cell - 1e-9)) for k in range(2))
        ii, jj = np.meshgrid(np.arange(nx), np.arange(nz), indexing="ij")
        self.centres = (np.stack([ii, jj], -1).reshape(-1, 2) + 0.5) * cell + lo
        inside = points_in_polygon(self.centres, polygon)
        self.dist = np.where(inside, np.inf, -np.inf).reshape(nx, nz)

    def with_boxes(self, boxes) -> np.ndarray:
        """The distance field if `boxes` were added (the field itself is unchanged).

        Only cells within `clearance` + one cell of the new footprints are updated, so values above
        the clearance may overstate the distance; the free test (>= clearance) stays exact.
        """
        if not boxes:
            return self.dist
        corners = np.concatenate([b.footprint() for b in boxes])
        margin = self.clearance + self.cell
        nx, nz = self.dist.shape
        i0, j0 = (int(np.floor((corners[:, k].min() - margin - self.origin[k]) / self.cell)) for k in range(2))
        i1, j1 = (int(np.ceil((corners[:, k].max() + margin - self.origin[k]) / self.cell)) for k in range(2))
        i0, j0, i1, j1 = max(i0, 0), max(j0, 0), min(i1, nx), min(j1, nz)
        out = self.dist.copy()
        if i0 >= i1 or j0 >= j1:
            return out
        cen = self.centres.reshape(nx, nz, 2)[i0:i1, j0:j1].reshape(-1, 2)
        c = np.array([b.center[[0, 2]] for b in boxes])
        h = np.array([b.half_size[[0, 2]] for b in boxes])
        y = np.array([b.yaw for b in boxes])
        d = footprint_sdf(cen, c, h, y).min(axis=1).reshape(i1 - i0, j1 - j0)
        out[i0:i1, j0:j1] = np.minimum(out[i0:i1, j0:j1], d)
        return out

    def add(self, boxes) -> None:
        self.dist = self.with_boxes(boxes)

    def grid(self, dist: np.ndarray | None = None) -> FreeSpaceGrid:
        d = self.dist if dist is None else dist
        return FreeSpaceGrid(self.cell, self.origin, d >= self.clearance, self.clearance)
