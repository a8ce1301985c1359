"""Interaction frames, postures and body–object distances for the `contact` and `goal_reach` metrics.

The rules (docs/metrics.md) use only the motion's joints and the target object's affordance, so
they apply alike to generated and ground-truth motion:

- posture (action, affordance height h): `sit` — pelvis y < h + 0.35 m; `lie` — pelvis y < h +
  0.35 m and the head within 0.35 m of the pelvis height (torso near horizontal); `step_up` — both
  ankles above h (the soles on the step). Other actions have no posture.
- an interaction frame: the posture holds and the pelvis moves slower than 0.3 m/s horizontally.
"""

from __future__ import annotations

import numpy as np
import trimesh

from scemos_jax.body.capsules import capsule_points
from scemos_jax.skeleton import PELVIS

INTERACTIONS = {"sit": "seat", "lie": "lie", "step_up": "step"}  # action -> affordance kind
SEATED_PELVIS_ABOVE = 0.35  # m above the surface: a standing pelvis (~0.9 m) stays above any seat rule
LYING_HEAD_PELVIS = 0.35    # m: |head y − pelvis y| when lying
SLOW_PELVIS = 0.3           # m/s horizontal
HEAD, ANKLES = 15, (7, 8)


def posture_ok(joints: np.ndarray, action: str, height: float) -> np.ndarray:
    """(T,) bool: frames of joints (T, 22, 3) in the posture `action` asks for, on a surface at `height` m."""
    pelvis_y = joints[:, PELVIS, 1]
    if action == "sit":
        return pelvis_y < height + SEATED_PELVIS_ABOVE
    if action == "lie":
        return (pelvis_y < height + SEATED_PELVIS_ABOVE) & (np.abs(joints[:, HEAD, 1] - pelvis_y) < LYING_HEAD_PELVIS)
    if action == "step_up":
        return joints[:, list(ANKLES), 1].min(axis=1) > height
    return np.ones(len(joints), bool)


def pelvis_speed(joints: np.ndarray, fps: float) -> np.ndarray:
    """(T,) horizontal pelvis speed, m/s (forward difference, the last frame repeats the previous)."""
    xz = joints[:, PELVIS][:, [0, 2]]
    if len(xz) < 2:
        return np.zeros(len(xz))
    v = np.linalg.norm(np.diff(xz, axis=0), axis=-1) * fps
    return np.append(v, v[-1])


def interaction_frames(joints: np.ndarray, fps: float, action: str, height: float) -> np.ndarray:
    """(T,) bool: the posture of `action` holds and the pelvis is slow (< 0.3 m/s)."""
    return posture_ok(joints, action, height) & (pelvis_speed(joints, fps) < SLOW_PELVIS)


def rectangle_distance(xz: np.ndarray, center, size, yaw: float) -> np.ndarray:
    """Distance (…,) m from points xz (…, 2) to an oriented rectangle: size (w across, d along yaw)."""
    fwd = np.array([np.sin(yaw), np.cos(yaw)])
    left = np.array([np.cos(yaw), -np.sin(yaw)])
    rel = np.asarray(xz, np.float64) - np.asarray(center, np.float64)
    u, v = np.abs(rel @ left) - size[0] / 2.0, np.abs(rel @ fwd) - size[1] / 2.0
    return np.hypot(np.maximum(u, 0.0), np.maximum(v, 0.0))


def object_mesh(scene_mesh, instance_id: int) -> trimesh.Trimesh:
    """The faces of one object instance of a dataset SceneMesh (vertices, faces, face_instance)."""
    faces = np.asarray(scene_mesh.faces)[np.asarray(scene_mesh.face_instance) == int(instance_id)]
    return trimesh.Trimesh(np.asarray(scene_mesh.vertices, np.float64), faces, process=False)


def body_object_clearance(joints: np.ndarray, obj: trimesh.Trimesh, samples_per_capsule: int = 5) -> np.ndarray:
    """(T,) metres: the smallest gap between the capsule body and the object's surface per frame
    (≤ 0 when a capsule reaches the surface or passes through it)."""
    pts, radii = capsule_points(joints, samples_per_capsule)  # (T, P, 3), (P,)
    t, p = pts.shape[:2]
    _, dist, _ = trimesh.proximity.closest_point(obj, pts.reshape(-1, 3))
    return (np.asarray(dist).reshape(t, p) - radii[None]).min(axis=1)
