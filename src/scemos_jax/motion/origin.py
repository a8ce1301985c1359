"""The start transform that canonicalisation removes from a motion: root (x, z) and yaw of frame 0."""

from __future__ import annotations

import dataclasses

import jax


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class MotionOrigin:
    """World placement of a motion's first frame (a JAX pytree; fields broadcast over a batch).

    x, z: root position on the floor plane (metres), shape () or (B,); yaw: heading (radians,
    yaw 0 faces +z), shape () or (B,). Host-path origins hold float64 numpy arrays.
    """

    x: object
    z: object
    yaw: object
