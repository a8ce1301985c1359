"""The procedural character: a 22-joint body with SMPL-like proportions in a few sizes.

Offsets are in the body frame (x = left, y = up, z = forward, metres) of a person standing
upright, and are scaled from a 1.70 m reference whose joint placement follows the SMPL neutral
rest pose. Bone lengths are fixed per character; the rig (motion_rig.py) keeps them exact.
"""

from __future__ import annotations

import dataclasses

import numpy as np

REFERENCE_HEIGHT = 1.70
BODY_HEIGHTS = (1.55, 1.63, 1.70, 1.78, 1.86)   # the body sizes the generator draws from, metres
FPS = 30.0

# Reference offsets from each joint's parent at 1.70 m (left side; right mirrors x).
_REF = {
    "hip": (0.068, -0.091, -0.005),        # from pelvis
    "spine1": (0.0, 0.119, -0.027),        # from pelvis
    "spine2": (0.0, 0.137, 0.026),
    "spine3": (0.0, 0.056, 0.002),
    "neck": (0.0, 0.214, -0.043),
    "head": (0.0, 0.079, 0.053),
    "collar": (0.080, 0.123, -0.030),      # from spine3
    "shoulder": (0.094, 0.013, -0.014),    # from collar
    "toe": (0.030, -0.054, 0.118),         # ankle -> toe ("foot" joint) with the foot flat
}
_REF_THIGH, _REF_SHIN = 0.382, 0.386
_REF_UPPER_ARM, _REF_FOREARM = 0.262, 0.251
_REF_ANKLE_HEIGHT = 0.084                  # ankle joint above the sole when standing
_REF_FOOT_WIDTH = 0.176                    # distance between the two ankles when standing


@dataclasses.dataclass(frozen=True)
class Character:
    """One body: its height (m) and its fixed offsets and bone lengths (m)."""

    height: float
    offsets: dict          # name -> (3,) float64 offset of the left-side joint in its parent's frame
    thigh: float
    shin: float
    upper_arm: float
    forearm: float
    ankle_height: float
    foot_width: float

    @property
    def leg(self) -> float:
        return self.thigh + self.shin

    @property
    def toe_height(self) -> float:
        """Height of the toe ("foot") joint above the sole with the foot flat."""
        return self.ankle_height + float(self.offsets["toe"][1])

    @property
    def step_length(self) -> float:
        """Walking step length (one foot to the other), m."""
        return 0.38 * self.height

    def standing_pelvis_height(self) -> float:
        """Pelvis above the sole when standing with a slight knee bend (legs at 98.5 % reach)."""
        hip = self.offsets["hip"]
        dx = self.foot_width / 2 - hip[0]
        vertical = np.sqrt((0.985 * self.leg) ** 2 - dx ** 2)
        return float(self.ankle_height + vertical - hip[1])


def make_character(height: float) -> Character:
    """A character of the given height (m), proportions scaled from the 1.70 m reference."""
    if not 1.2 <= height <= 2.2:
        raise ValueError(f"character height {height} m is outside 1.2..2.2 m")
    s = height / REFERENCE_HEIGHT
    offsets = {k: np.asarray(v, np.float64) * s for k, v in _REF.items()}
    return Character(height=float(height), offsets=offsets, thigh=_REF_THIGH * s, shin=_REF_SHIN * s,
                     upper_arm=_REF_UPPER_ARM * s, forearm=_REF_FOREARM * s,
                     ankle_height=_REF_ANKLE_HEIGHT * s, foot_width=_REF_FOOT_WIDTH * s)


def draw_character(rng: np.random.Generator) -> Character:
    """One of BODY_HEIGHTS, chosen by the rng."""
    return make_character(float(BODY_HEIGHTS[int(rng.integers(len(BODY_HEIGHTS)))]))
