"""Motion representation: exactly invertible 263-d features, contacts, resampling, normalisation."""

from scemos_jax.motion.contacts import foot_contacts
from scemos_jax.motion.features import (features_from_joints, features_from_joints_jax, joints_from_features,
                                        joints_from_features_jax)
from scemos_jax.motion.heading import body_heading
from scemos_jax.motion.normalize import NormStats, compute_stats, denormalize, load_stats, normalize, save_stats
from scemos_jax.motion.origin import MotionOrigin
from scemos_jax.motion.resample import resample
from scemos_jax.motion.trajectory import trajectory_from_features, with_trajectory

__all__ = [
    "MotionOrigin", "NormStats", "body_heading", "compute_stats", "denormalize", "features_from_joints",
    "features_from_joints_jax", "foot_contacts", "joints_from_features", "joints_from_features_jax",
    "load_stats", "normalize", "resample", "save_stats", "trajectory_from_features", "with_trajectory",
]
