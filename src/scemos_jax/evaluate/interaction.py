"""Interaction frames, postures and body–object distances for the `contact` and `goal_reach` metrics.

The rules (docs/metrics.md) use only the motion's joints and the target object's affordance, so
they apply alike to generated and ground-truth motion:

- posture (action, affordance height h): `sit` — pelvis y < h + 0.35 m; `lie` — pelvis y < h +
  0.35 m and the head within 0.35 m of the pelvis height (torso near horizontal); `step_up` — both
  ankles above h (the soles on the step). Other actions have no posture.
- an interaction frame: the posture holds and the pelvis moves slower than 0.3 m/s horizontally.

The strict `on_target` rule (metrics.on_target_ok) adds: over an affordance rectangle, the trunk's
tilt, standing (legs extended) and both ankles on a step top, each for one pose.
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


# --- the strict on-target rules (metrics.on_target_ok) -------------------------------------------

ON_SEAT_ABOVE = 0.3      # m: seated on the seat, h <= pelvis y <= h + 0.3
LYING_TRUNK_DEG = 30.0   # deg: lying, the trunk (pelvis -> neck) within this of horizontal
STANDING_PELVIS = 0.6    # m of pelvis above the lower ankle: seated ~0.45, standing >= 0.7
NECK = 12


def over_area(xz: np.ndarray, spec: dict) -> np.ndarray:
    """(…,) bool: points xz (…, 2) over the spec's rectangle (centre, size, yaw)."""
    return rectangle_distance(xz, spec["center"], spec["size"], float(spec["yaw"])) <= 0.0


def trunk_tilt_deg(pose: np.ndarray) -> float:
    """Angle in degrees between the trunk (pelvis -> neck) of one pose (22, 3) and the horizontal."""
    v = pose[NECK] - pose[PELVIS]
    return float(np.degrees(np.arctan2(abs(v[1]), np.hypot(v[0], v[2]))))


def standing(pose: np.ndarray) -> bool:
    """The pelvis of one pose (22, 3) at least 0.6 m above its lower ankle (legs extended)."""
    return bool(pose[PELVIS, 1] - pose[list(ANKLES), 1].min() >= STANDING_PELVIS)


def on_step(pose: np.ndarray, spec: dict) -> bool:
    """Both ankles of one pose over the step's top rectangle and above its surface."""
    ankles = pose[list(ANKLES)]
    return bool(over_area(ankles[:, [0, 2]], spec).all() and (ankles[:, 1] > float(spec["height"])).all())


def touches(pose: np.ndarray, obj: trimesh.Trimesh, distance: float) -> bool:
    """The capsule body of one pose within `distance` m of the object's surface."""
    return bool(body_object_clearance(pose[None], obj)[0] <= distance)
