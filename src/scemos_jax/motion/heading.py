"""Body heading (yaw) per frame from the hip and shoulder "across" vectors (docs/conventions.md).

across = (L hip - R hip) + (L shoulder - R shoulder) points to the body's left; with left =
(cos θ, 0, -sin θ) the heading is θ = atan2(-across_z, across_x). When the across vector is nearly
vertical (lying on one's side) its floor projection carries no heading, so the frame keeps the
previous frame's heading; leading such frames take the first usable heading, and a sequence with
none gets heading 0.
"""

from __future__ import annotations

import jax
import numpy as np

from scemos_jax.rotations import array_namespace
from scemos_jax.skeleton import LEFT_HIP, LEFT_SHOULDER, RIGHT_HIP, RIGHT_SHOULDER

# A frame's heading is usable when |across projected on the floor| > this fraction of |across|
# (the across vector is more than ~5.7° away from vertical).
HEADING_MIN_HORIZONTAL = 0.1


def _cummax(xp, a):
    return np.maximum.accumulate(a, axis=-1) if xp is np else jax.lax.cummax(a, axis=a.ndim - 1)


def body_heading(joints):
    """Heading θ (..., T) in radians of world joints (..., T, 22, 3), with the fallback above."""
    xp = array_namespace(joints)
    joints = xp.asarray(joints)
    across = (joints[..., LEFT_HIP, :] - joints[..., RIGHT_HIP, :]
              + joints[..., LEFT_SHOULDER, :] - joints[..., RIGHT_SHOULDER, :])
    ax, az = across[..., 0], across[..., 2]
    horizontal2 = ax * ax + az * az
    total2 = xp.sum(across * across, axis=-1)
    usable = (horizontal2 > HEADING_MIN_HORIZONTAL**2 * total2) & (total2 > 1e-12)
    raw = xp.arctan2(xp.where(usable, -az, 0.0), xp.where(usable, ax, 1.0))
    frames = xp.arange(joints.shape[-3])
    last = _cummax(xp, xp.where(usable, frames, -1))
    first = xp.argmax(usable, axis=-1)[..., None]
    source = xp.where(last >= 0, last, first)
    heading = xp.take_along_axis(raw, source, axis=-1)
    return xp.where(xp.any(usable, axis=-1, keepdims=True), heading, 0.0)
