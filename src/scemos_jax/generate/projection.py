"""Scene projection: per-frame root offsets that take a generated body out of the solids it is in.

The decoder reads a local height map but nothing stops its pose from sinking into the floor or
into the seat it arrives at, and the planner's path can brush furniture; on the validation rooms
two in five generated frames had the capsule body more than 5 cm inside a solid. This step moves
the whole body of each frame by a small offset, the pose untouched:

1. the body is the capsule body of `body.capsules` (21 capsules, 5 samples each), the scene a
   signed distance field (`scene.sdf.VoxelSDF`, VOXEL metres: coarser than the evaluation's
   2 cm grid, so the projection is not fitted to the metric's own field), closed: everything
   beyond the walls is solid, so a body that crossed a wall is pushed back into the room (in an
   open field the two faces of a thin wall push a leg both ways and the pushes cancel);
2. each of ITERATIONS (25) steps moves every frame by the mean over its penetrating samples of
   (depth × the field's outward gradient there); the offset is capped at MAX_SHIFT;
3. between ROUNDS of steps the offsets are smoothed over time (a Gaussian of SMOOTH_FRAMES) so
   that the body does not jitter; the last round is not smoothed, so what it resolves stays.

Offsets do not accumulate along the motion (each frame has its own), so the path keeps its
course: a body that walks through a table is pushed out by at most MAX_SHIFT (0.5 m), not rerouted.
Offsets are per frame (T, 3) metres, added to every joint.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np
import scipy.ndimage

from scemos_jax.body.capsules import capsule_points

VOXEL = 0.04  # m: the projection's field
Y_RANGE = (-0.3 - VOXEL / 2, 2.4)  # voxel centres at ±VOXEL/2 about y = 0, so the floor's surface reads y = 0
ITERATIONS = 25
ROUNDS = 3
MAX_SHIFT = 0.5  # m (validation rooms, open field: 0.3 m and 10 steps left 0.054 of frames colliding; 0.5 m and 25 steps 0.035; closed 0.013)
SMOOTH_FRAMES = 2.0  # Gaussian sigma, frames
_CACHE_SIZE = 32


def _outward(sdf, points: np.ndarray) -> np.ndarray:
    """(N, 3) unit gradient of the field at points (N, 3), central differences one voxel wide."""
    grad = np.empty_like(points)
    for axis in range(3):
        step = np.zeros(3)
        step[axis] = sdf.voxel
        grad[:, axis] = sdf(points + step) - sdf(points - step)
    return grad / np.maximum(np.linalg.norm(grad, axis=1, keepdims=True), 1e-9)


def root_offsets(joints: np.ndarray, sdf) -> np.ndarray:
    """(T, 3) float64 metres to add to every joint of each frame of `joints` (T, 22, 3) so that its
    capsule body leaves the solids of `sdf` (a callable field with `.voxel`: scene.sdf.VoxelSDF)."""
    joints = np.asarray(joints, np.float64)
    points, radii = capsule_points(joints)  # (T, P, 3), (P,)
    t, p = points.shape[:2]
    shift = np.zeros((t, 3))
    for r in range(ROUNDS):
        for _ in range(ITERATIONS):
            moved = (points + shift[:, None]).reshape(-1, 3)
            depth = np.maximum(radii[None] - sdf(moved).reshape(t, p), 0.0)
            inside = depth > 0
            if not inside.any():
                break
            push = depth[..., None] * _outward(sdf, moved).reshape(t, p, 3)
            shift += push.sum(axis=1) / np.maximum(inside.sum(axis=1), 1)[:, None]
            norm = np.linalg.norm(shift, axis=1, keepdims=True)
            shift *= np.minimum(1.0, MAX_SHIFT / np.maximum(norm, 1e-12))
        if r < ROUNDS - 1:
            shift = scipy.ndimage.gaussian_filter1d(shift, SMOOTH_FRAMES, axis=0, mode="nearest")
    return shift


_fields: dict[str, Any] = {}


def scene_field(mesh) -> Any:
    """The projection's field of a scene mesh (trimesh), built once per mesh content (a few seconds)."""
    from scemos_jax.scene.sdf import VoxelSDF

    vertices, faces = np.ascontiguousarray(mesh.vertices, np.float64), np.ascontiguousarray(mesh.faces, np.int64)
    key = hashlib.sha256(vertices.tobytes() + faces.tobytes()).hexdigest()
    if key not in _fields:
        if len(_fields) >= _CACHE_SIZE:
            _fields.pop(next(iter(_fields)))
        _fields[key] = VoxelSDF(mesh, voxel=VOXEL, y_range=Y_RANGE, closed=True)
    return _fields[key]
