"""The 22-joint SMPL body skeleton shared by every part of the project (DESIGN §3).

Axes: y up, metres. A body with yaw 0 faces +z; its left is +x.
"""

from __future__ import annotations

import numpy as np

JOINT_NAMES = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee",
    "spine2", "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot",
    "neck", "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist",
)
NUM_JOINTS = 22

# Parent of each joint (-1 for the root), SMPL order.
PARENTS = np.array(
    [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19], dtype=np.int32
)

KINEMATIC_CHAINS = (
    (0, 2, 5, 8, 11),
    (0, 1, 4, 7, 10),
    (0, 3, 6, 9, 12, 15),
    (9, 14, 17, 19, 21),
    (9, 13, 16, 18, 20),
)

PELVIS = 0
LEFT_HIP, RIGHT_HIP = 1, 2
LEFT_SHOULDER, RIGHT_SHOULDER = 16, 17
HEAD = 15
# Feet: (ankle, toe) per side.
LEFT_FOOT = (7, 10)
RIGHT_FOOT = (8, 11)
FOOT_JOINTS = (7, 10, 8, 11)  # order of the 4 contact channels: L ankle, L toe, R ankle, R toe


def yaw_forward(yaw):
    """Unit forward vector (x, z) for yaw θ: (sin θ, cos θ)."""
    return np.stack([np.sin(yaw), np.cos(yaw)], axis=-1)


def yaw_left(yaw):
    """Unit left vector (x, z) for yaw θ: (cos θ, -sin θ)."""
    return np.stack([np.cos(yaw), -np.sin(yaw)], axis=-1)
