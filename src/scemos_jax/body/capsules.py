"""The capsule body (joint indices as in docs/conventions.md): one radius per bone, shared by the
data generator, the metrics and the tests for contact and penetration.

A capsule is the set of points within `radius` of the segment joint_a -> joint_b (a sphere when
a == b). Radii are small enough that a body resting on a seat or a bed touches it without entering
it; see docs/synthetic_motions.md for the table.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

# (joint_a, joint_b, radius in metres), SMPL joint indices.
CAPSULES: tuple = (
    (1, 2, 0.075),     # pelvis band, hip to hip
    (1, 4, 0.070),     # left thigh
    (2, 5, 0.070),     # right thigh
    (4, 7, 0.050),     # left shin
    (5, 8, 0.050),     # right shin
    (7, 10, 0.025),    # left foot, ankle to toe
    (8, 11, 0.025),    # right foot
    (0, 3, 0.090),     # lower back
    (3, 6, 0.100),     # belly / lower chest
    (6, 9, 0.100),     # chest
    (9, 12, 0.060),    # upper chest to neck
    (12, 15, 0.050),   # neck
    (15, 15, 0.095),   # head (sphere)
    (9, 13, 0.050),    # left collar
    (9, 14, 0.050),    # right collar
    (13, 16, 0.050),   # left shoulder
    (14, 17, 0.050),   # right shoulder
    (16, 18, 0.045),   # left upper arm
    (17, 19, 0.045),   # right upper arm
    (18, 20, 0.035),   # left forearm
    (19, 21, 0.035),   # right forearm
)
CAPSULE_NAMES = (
    "pelvis", "left_thigh", "right_thigh", "left_shin", "right_shin", "left_foot", "right_foot",
    "lower_back", "belly", "chest", "upper_chest", "neck", "head", "left_collar", "right_collar",
    "left_shoulder", "right_shoulder", "left_upper_arm", "right_upper_arm", "left_forearm", "right_forearm",
)
_A = np.array([c[0] for c in CAPSULES])
_B = np.array([c[1] for c in CAPSULES])
RADII = np.array([c[2] for c in CAPSULES])


def capsule_points(joints, samples_per_capsule: int = 5):
    """Points along each capsule's axis and their radii.

    joints (..., 22, 3) metres -> points (..., C * S, 3) and radii (C * S,), where C = len(CAPSULES)
    and S = samples_per_capsule (evenly spaced from joint_a to joint_b, both ends included).
    """
    joints = np.asarray(joints)
    if joints.shape[-2:] != (22, 3):
        raise ValueError(f"joints must have shape (..., 22, 3), got {joints.shape}")
    if samples_per_capsule < 1:
        raise ValueError("samples_per_capsule must be >= 1")
    s = np.linspace(0.0, 1.0, samples_per_capsule) if samples_per_capsule > 1 else np.zeros(1)
    a, b = joints[..., _A, :], joints[..., _B, :]                      # (..., C, 3)
    pts = a[..., :, None, :] + (b - a)[..., :, None, :] * s[:, None]   # (..., C, S, 3)
    pts = pts.reshape(*joints.shape[:-2], len(CAPSULES) * len(s), 3)
    return pts, np.repeat(RADII, len(s))


def capsule_clearance(joints, sdf_fn: Callable, samples_per_capsule: int = 5) -> np.ndarray:
    """Distance from each capsule's surface to the scene, (..., C) metres (negative = inside).

    sdf_fn maps (N, 3) points to (N,) signed distances (negative inside solids).
    """
    pts, radii = capsule_points(joints, samples_per_capsule)
    lead = pts.shape[:-2]
    d = np.asarray(sdf_fn(pts.reshape(-1, 3)), np.float64).reshape(*lead, len(CAPSULES), -1)
    return (d - radii.reshape(len(CAPSULES), -1)).min(axis=-1)


def penetration_depth(joints, sdf_fn: Callable, samples_per_capsule: int = 5) -> np.ndarray:
    """Deepest penetration of the capsule body into the scene, (...) metres, >= 0.

    max over capsules and axis samples of radius - sdf(point), clipped at 0.
    """
    return np.maximum(-capsule_clearance(joints, sdf_fn, samples_per_capsule).min(axis=-1), 0.0)
