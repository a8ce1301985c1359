"""body: the capsule body shared by the generator, the metrics and the tests (capsules.py)."""

from scemos_jax.body.capsules import CAPSULE_NAMES, CAPSULES, capsule_clearance, capsule_points, penetration_depth

__all__ = ["CAPSULES", "CAPSULE_NAMES", "capsule_clearance", "capsule_points", "penetration_depth"]
