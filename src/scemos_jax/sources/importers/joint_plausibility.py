"""Does a motion look like world joints in metres, y up, SMPL order? If not, say which fix to apply.

Units come from the leg bones (hip to knee to ankle: rigid, about 0.8 m for an adult whatever the
pose), so millimetres or centimetres stand out by a factor of 1000 or 100. The up axis is the one
the pelvis-to-head direction points along in most frames; when that is not +y, the fix is the
signed permutation of the axes that puts it on +y and keeps the body right-handed (left hip, up
and the feet's forward direction), so a plain y <-> z swap and a z-up export each get their own.
A sequence that lies down in every frame cannot be told from a z-up one by its joints alone; it
is refused too (its upright axis is not y), as docs/import_joints.md says.
"""

from __future__ import annotations

import itertools
from typing import Optional

import numpy as np

PELVIS, L_HIP, R_HIP, L_KNEE, R_KNEE, L_ANKLE, R_ANKLE, L_FOOT, R_FOOT, HEAD = 0, 1, 2, 4, 5, 7, 8, 10, 11, 15
LEG_METRES = (0.3, 1.5)  # hip-to-ankle length of a small child to a very tall adult
_UNITS = (("millimetres", 1000), ("centimetres", 100))
_UPRIGHT_COS = 0.7  # pelvis-to-head within 45 degrees of an axis
_MIN_UPRIGHT = 0.05  # share of frames upright along +y below which y is not the up axis
_MAX_FRAMES = 512  # frames looked at (evenly spaced): enough for a median, cheap for long sequences


def _leg_length(j: np.ndarray) -> float:
    legs = [np.linalg.norm(j[:, a] - j[:, b], axis=-1) + np.linalg.norm(j[:, b] - j[:, c], axis=-1)
            for a, b, c in ((L_HIP, L_KNEE, L_ANKLE), (R_HIP, R_KNEE, R_ANKLE))]
    return float(np.median((legs[0] + legs[1]) / 2))


def _upright_fraction(j: np.ndarray) -> float:
    up = j[:, HEAD] - j[:, PELVIS]
    return float(np.mean(up[:, 1] > _UPRIGHT_COS * np.linalg.norm(up, axis=-1)))


def _right_handed_fraction(j: np.ndarray) -> float:
    left, up = j[:, L_HIP] - j[:, R_HIP], j[:, HEAD] - j[:, PELVIS]
    forward = (j[:, L_FOOT] + j[:, R_FOOT] - j[:, L_ANKLE] - j[:, R_ANKLE]) / 2
    return float(np.mean(np.einsum("ti,ti->t", np.cross(left, up), forward) > 0))


def _fix_text(perm: tuple, signs: tuple) -> str:
    if signs == (1, 1, 1):
        return f"joints[..., {list(perm)}]"
    if perm == (0, 1, 2):
        return f"joints * {list(signs)}"
    return f"joints[..., {list(perm)}] * {list(signs)}"


def _up_axis_fix(j: np.ndarray) -> Optional[str]:
    """The axis transform that makes `j` upright along +y (right-handed where that can be told)."""
    best = None
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            t = j[..., list(perm)] * np.asarray(signs, np.float64)
            if _upright_fraction(t) < 0.5:
                continue
            proper = round(float(np.linalg.det(np.eye(3)[list(perm)] * np.asarray(signs)[:, None]))) == 1
            # Prefer a right-handed result, then a rotation, then the most axes left alone, then fewest flips.
            kept = sum(p == i and s == 1 for i, (p, s) in enumerate(zip(perm, signs)))
            rank = (_right_handed_fraction(t) < 0.5, not proper, -kept, signs.count(-1))
            if best is None or rank < best[0]:
                best = (rank, _fix_text(perm, signs))
    return None if best is None else best[1]


def implausible(joints: np.ndarray) -> Optional[str]:
    """Why joints (T, 22, 3) do not look like metres with y up, with the fix to apply; None if they do."""
    j = np.asarray(joints[np.linspace(0, len(joints) - 1, min(len(joints), _MAX_FRAMES)).astype(int)], np.float64)
    leg = _leg_length(j)
    lo, hi = LEG_METRES
    if not lo <= leg <= hi:
        for unit, factor in _UNITS:
            if lo * factor <= leg <= hi * factor:
                return (f"the legs (hip to ankle) are {leg:.4g} long: the joints look like {unit}; "
                        f"convert them to metres (joints / {factor})")
        return f"the legs (hip to ankle) are {leg:.4g} long, implausible in metres: check the units and the joint order"
    if _upright_fraction(j) >= _MIN_UPRIGHT:
        return None  # y up in some frames (the rest may lie down or bend over)
    fix = _up_axis_fix(j)
    if fix is None:
        return None  # no axis is clearly up (the whole sequence lies down?): nothing to suggest
    return (f"the pelvis-to-head direction is almost never along +y: the joints are not y up; convert them "
            f"with {fix}")
