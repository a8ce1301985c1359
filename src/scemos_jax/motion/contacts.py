"""Foot contact labels for the 4 foot joints (L ankle, L toe, R ankle, R toe; skeleton.FOOT_JOINTS).

A foot joint is in contact in frame t when its speed over [t, t+1] is below CONTACT_SPEED and, if a
ground height per frame is given, its height above that ground is below CONTACT_HEIGHT (per joint).
Labels have T-1 frames, aligned with the motion features.
"""

from __future__ import annotations

import numpy as np

from scemos_jax.rotations import array_namespace
from scemos_jax.skeleton import FOOT_JOINTS, NUM_JOINTS

CONTACT_SPEED = 0.5  # m/s: a planted foot joint moves slower than this
CONTACT_HEIGHT = (0.12, 0.08, 0.12, 0.08)  # m above the supporting surface: ankle, toe, ankle, toe


def foot_contacts(joints, fps: float, ground_height=None, speed_threshold: float = CONTACT_SPEED,
                  height_threshold=CONTACT_HEIGHT):
    """0/1 contact labels (..., T-1, 4) float32 of world joints (..., T, 22, 3) at `fps`.

    ground_height: optional height (m) of the supporting surface under the feet, shape (..., T)
    (one per frame) or (..., T, 4) (one per foot joint).
    """
    xp = array_namespace(joints, ground_height)
    joints = xp.asarray(joints)
    if joints.ndim < 3 or joints.shape[-2:] != (NUM_JOINTS, 3) or joints.shape[-3] < 2:
        raise ValueError(f"foot_contacts: expected joints (..., T>=2, 22, 3), got {tuple(joints.shape)}")
    feet = joints[..., list(FOOT_JOINTS), :]
    step = feet[..., 1:, :, :] - feet[..., :-1, :, :]
    speed = xp.sqrt(xp.sum(step * step, axis=-1)) * float(fps)
    contact = speed < speed_threshold
    if ground_height is not None:
        ground = xp.asarray(ground_height)
        if ground.shape == joints.shape[:-2]:
            ground = ground[..., None]
        if ground.shape[-2:] not in ((joints.shape[-3], 4), (joints.shape[-3], 1)):
            raise ValueError(f"foot_contacts: ground_height must be (..., T) or (..., T, 4) for joints "
                             f"{tuple(joints.shape)}, got {tuple(ground.shape)}")
        height = feet[..., :-1, :, 1] - ground[..., :-1, :]
        contact = contact & (height < xp.asarray(np.asarray(height_threshold, np.float32)))
    return contact.astype(xp.float32)
