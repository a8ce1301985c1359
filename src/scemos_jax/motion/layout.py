"""Index layout of the per-frame motion feature vector (HumanML3D-style, 22 joints). See docs/features.md.

Every consumer (models, refiner, metrics, normalisation) takes slices from here; nothing hard-codes
an index. Bump FEATURE_LAYOUT_VERSION whenever the meaning of any index changes (caches key on it).
"""

from __future__ import annotations

FEATURE_LAYOUT_VERSION = 1
NUM_JOINTS = 22

ROOT_YAW_VEL = slice(0, 1)        # wrapped yaw difference per second (rad/s)
ROOT_PLANAR_VEL = slice(1, 3)     # root (x, z) velocity in the body frame of frame t (m/s): (left, forward)
ROOT_HEIGHT = slice(3, 4)         # world y of the root (m)
RIC = slice(4, 4 + 21 * 3)        # joints 1..21 relative to the root, in the body frame (m)
ROT6D = slice(67, 67 + 21 * 6)    # local 6D rotations of joints 1..21 (continuous 6D)
JOINT_VEL = slice(193, 193 + 22 * 3)  # velocities of all 22 joints in the body frame (m/s)
CONTACTS = slice(259, 263)        # foot contacts: L ankle, L toe, R ankle, R toe (0/1)
FEATURE_DIM = 263

# Groups within which the normalisation std is averaged (HumanML3D recipe).
GROUPS = {
    "root_yaw_vel": ROOT_YAW_VEL,
    "root_planar_vel": ROOT_PLANAR_VEL,
    "root_height": ROOT_HEIGHT,
    "ric": RIC,
    "rot6d": ROT6D,
    "joint_vel": JOINT_VEL,
    "contacts": CONTACTS,
}

# The trajectory the refiner predicts, and the inputs it may see (they do not reveal the trajectory).
TRAJECTORY = (ROOT_YAW_VEL, ROOT_PLANAR_VEL)
