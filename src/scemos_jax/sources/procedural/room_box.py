"""Oriented boxes (yaw about +y only): the solids every synthetic room is built from."""

from __future__ import annotations

import dataclasses

import numpy as np

from scemos_jax.rotations import yaw_to_matrix


@dataclasses.dataclass(frozen=True)
class Box:
    """A solid box. Local axes: x = the box's left, y = up, z = its forward (yaw 0 faces +z).

    center: (3,) metres; half_size: (3,) metres along the local axes; yaw: rad about +y;
    instance_id: the furniture instance it belongs to, -1 for walls.
    """

    center: np.ndarray
    half_size: np.ndarray
    yaw: float
    instance_id: int

    def __post_init__(self):
        object.__setattr__(self, "center", np.asarray(self.center, np.float64).reshape(3))
        object.__setattr__(self, "half_size", np.asarray(self.half_size, np.float64).reshape(3))
        object.__setattr__(self, "yaw", float(self.yaw))
        object.__setattr__(self, "instance_id", int(self.instance_id))

    @property
    def rotation(self) -> np.ndarray:
        return yaw_to_matrix(self.yaw)

    @property
    def top(self) -> float:
        return float(self.center[1] + self.half_size[1])

    @property
    def bottom(self) -> float:
        return float(self.center[1] - self.half_size[1])

    def to_local(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) world points -> (N, 3) box-frame points."""
        return (np.asarray(points, np.float64) - self.center) @ self.rotation

    def corners(self) -> np.ndarray:
        """(8, 3) world corners; index bits (x, y, z) = (i & 1, i >> 1 & 1, i >> 2 & 1), bit 1 = +half."""
        idx = np.arange(8)
        signs = np.stack([(idx & 1) * 2 - 1, (idx >> 1 & 1) * 2 - 1, (idx >> 2 & 1) * 2 - 1], axis=1)
        return self.center + (signs * self.half_size) @ self.rotation.T

    def footprint(self) -> np.ndarray:
        """(4, 2) x, z corners of the box seen from above, in order around the box."""
        c = np.cos(self.yaw), np.sin(self.yaw)
        left = np.array([c[0], -c[1]]) * self.half_size[0]
        fwd = np.array([c[1], c[0]]) * self.half_size[2]
        xz = self.center[[0, 2]]
        return np.stack([xz - left - fwd, xz + left - fwd, xz + left + fwd, xz - left + fwd])

    def sdf(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) world points -> (N,) signed distance in metres (negative inside)."""
        return box_sdf(np.asarray(points, np.float64), self.center[None], self.half_size[None],
                       np.array([self.yaw]))[:, 0]

    def to_json(self) -> dict:
        return {"center": self.center.tolist(), "half_size": self.half_size.tolist(),
                "yaw": self.yaw, "instance_id": self.instance_id}


def box_sdf(points: np.ndarray, centers: np.ndarray, half_sizes: np.ndarray, yaws: np.ndarray) -> np.ndarray:
    """Exact signed distance of N points to each of B yaw-rotated boxes.

    points (N, 3), centers (B, 3), half_sizes (B, 3), yaws (B,) -> (N, B) metres, negative inside.
    """
    d = points[:, None, :] - centers[None]                       # (N, B, 3)
    c, s = np.cos(yaws)[None], np.sin(yaws)[None]
    # Local coordinates: project onto the box's left (c, 0, -s) and forward (s, 0, c) axes.
    lx = d[..., 0] * c - d[..., 2] * s
    lz = d[..., 0] * s + d[..., 2] * c
    q = np.stack([np.abs(lx), np.abs(d[..., 1]), np.abs(lz)], axis=-1) - half_sizes[None]
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    inside = np.minimum(q.max(axis=-1), 0.0)
    return outside + inside


def footprint_sdf(xz: np.ndarray, centers_xz: np.ndarray, half_xz: np.ndarray, yaws: np.ndarray) -> np.ndarray:
    """Signed 2D distance (seen from above) of N x,z points to B rotated rectangles -> (N, B) metres.

    centers_xz (B, 2); half_xz (B, 2) = half width along the box's left, half depth along its forward.
    """
    d = xz[:, None, :] - centers_xz[None]
    c, s = np.cos(yaws)[None], np.sin(yaws)[None]
    lx = d[..., 0] * c - d[..., 1] * s
    lz = d[..., 0] * s + d[..., 1] * c
    q = np.stack([np.abs(lx), np.abs(lz)], axis=-1) - half_xz[None]
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


def stack_boxes(boxes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """list[Box] -> centers (B, 3), half_sizes (B, 3), yaws (B,) float64 arrays."""
    if not boxes:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0,))
    return (np.stack([b.center for b in boxes]), np.stack([b.half_size for b in boxes]),
            np.array([b.yaw for b in boxes]))
