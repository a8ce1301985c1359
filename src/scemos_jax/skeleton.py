"""The 22-joint SMPL body skeleton shared by every part of the project (docs/conventions.md).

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


# Children of each joint, derived from PARENTS (joint 9, spine3, has three: neck and both collars).
CHILDREN = tuple(tuple(int(c) for c in np.nonzero(PARENTS == j)[0]) for j in range(NUM_JOINTS))

# A symmetric SMPL-like T-pose for a 1.70 m person: offset of each joint from its parent (metres),
# y up, facing +z, left +x, arms straight out along ±x, toes pointing forward.
_REST_OFFSETS_170 = np.array([
    [0.000, 0.000, 0.000],    # pelvis (root: no offset)
    [0.060, -0.090, 0.000],   # left hip
    [-0.060, -0.090, 0.000],  # right hip
    [0.000, 0.120, -0.020],   # spine1
    [0.000, -0.380, 0.000],   # left knee
    [0.000, -0.380, 0.000],   # right knee
    [0.000, 0.135, 0.020],    # spine2
    [0.000, -0.400, -0.020],  # left ankle
    [0.000, -0.400, -0.020],  # right ankle
    [0.000, 0.055, 0.000],    # spine3
    [0.000, -0.055, 0.130],   # left foot (ball of the foot)
    [0.000, -0.055, 0.130],   # right foot
    [0.000, 0.210, -0.020],   # neck
    [0.070, 0.110, -0.010],   # left collar
    [-0.070, 0.110, -0.010],  # right collar
    [0.000, 0.090, 0.050],    # head
    [0.120, 0.045, -0.010],   # left shoulder
    [-0.120, 0.045, -0.010],  # right shoulder
    [0.260, 0.000, 0.000],    # left elbow
    [-0.260, 0.000, 0.000],   # right elbow
    [0.250, 0.000, 0.000],    # left wrist
    [-0.250, 0.000, 0.000],   # right wrist
])
# Heights above the floor in the template pose (for height 1.70 m; they scale with height).
REST_ANKLE_HEIGHT = 0.080   # ankle joint above the sole
REST_HEAD_TOP = 0.140       # top of the skull above the head joint
REST_PELVIS_HEIGHT = 0.950  # hip drop + thigh + shin + ankle height


def rest_template(height: float = 1.7) -> np.ndarray:
    """SMPL-like T-pose bone offsets (22, 3) float64 in metres for a person `height` metres tall.

    Offset j is joint j's position minus its parent's in the rest pose (row 0 is zero). Stature
    (floor to top of head) scales every offset uniformly.
    """
    if not np.isfinite(height) or height <= 0:
        raise ValueError(f"rest_template: height must be a positive number of metres, got {height!r}")
    return _REST_OFFSETS_170 * (float(height) / 1.70)


def rest_joints(height: float = 1.7, offsets: np.ndarray | None = None) -> np.ndarray:
    """World joints (22, 3) of the T-pose standing on the floor (y=0) at the origin, facing +z.

    offsets: (22, 3) bone offsets (default `rest_template(height)`); the pelvis is placed so the
    lower ankle sits REST_ANKLE_HEIGHT·height/1.7 above the floor.
    """
    off = rest_template(height) if offsets is None else np.asarray(offsets, dtype=np.float64)
    joints = np.zeros((NUM_JOINTS, 3))
    for j in range(1, NUM_JOINTS):
        joints[j] = joints[PARENTS[j]] + off[j]
    lowest_ankle = min(joints[LEFT_FOOT[0], 1], joints[RIGHT_FOOT[0], 1])
    joints[:, 1] += REST_ANKLE_HEIGHT * float(height) / 1.70 - lowest_ankle
    return joints
