"""The trajectory refiner: root velocities from root-invariant motion features.

Input channels, derived from the 263-d (normalised) features by `root_invariant_features`:
  RIC (63)        joints 1..21 relative to the root, body frame
  ROT6D (126)     local 6D rotations of joints 1..21
  rel. vel. (63)  JOINT_VEL of joints 1..21 minus JOINT_VEL of joint 0 (the root), per axis
  CONTACTS (4)    foot contacts
  [ROOT_HEIGHT (1) only when `use_root_height`]
  = 256 channels (257 with the root height).
ROOT_YAW_VEL, ROOT_PLANAR_VEL and the root's own velocity are never seen. The subtraction is done
on normalised features; it equals the normalised root-relative velocity up to a constant offset
(absorbed by the first layer's bias) because the normalisation shares one std across the
JOINT_VEL group (HumanML3D recipe, `motion.layout.GROUPS`).
Output (B, T, 3): yaw velocity and body-frame planar velocity, in the layout's channel order
(TRAJECTORY = ROOT_YAW_VEL, ROOT_PLANAR_VEL), in the same (normalised) units as the features.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from scemos_jax.errors import ScemosError
from scemos_jax.models.layers import Conv1D, DilatedResStack, activation
from scemos_jax.motion.layout import CONTACTS, FEATURE_DIM, JOINT_VEL, NUM_JOINTS, RIC, ROOT_HEIGHT, ROT6D


def root_invariant_features(motion: jax.Array, use_root_height: bool = False) -> jax.Array:
    """(B, T, 263) -> (B, T, 256) (or 257 with the root height) refiner inputs, as documented above."""
    if motion.shape[-1] != FEATURE_DIM:
        raise ScemosError(f"refiner input must have {FEATURE_DIM} features, got {motion.shape[-1]}")
    vel = motion[..., JOINT_VEL].reshape(*motion.shape[:-1], NUM_JOINTS, 3)
    rel_vel = (vel[..., 1:, :] - vel[..., :1, :]).reshape(*motion.shape[:-1], (NUM_JOINTS - 1) * 3)
    parts = [motion[..., RIC], motion[..., ROT6D], rel_vel, motion[..., CONTACTS]]
    if use_root_height:
        parts.append(motion[..., ROOT_HEIGHT])
    return jnp.concatenate(parts, axis=-1)


class TrajectoryRefiner(nn.Module):
    """Light 1D conv net: conv_in, `num_stacks` dilated residual stacks, conv_out to 3 channels."""

    width: int = 256
    num_stacks: int = 2
    depth: int = 3
    dilation_growth: int = 3
    norm: str = "layer"
    act: str = "silu"
    causal: bool = False
    use_root_height: bool = False

    @nn.compact
    def __call__(self, motion: jax.Array) -> jax.Array:
        """motion (B, T, 263) normalised features -> trajectory (B, T, 3)."""
        x = root_invariant_features(motion, self.use_root_height)
        h = activation(self.act)(Conv1D(self.width, 3, causal=self.causal)(x))
        for _ in range(self.num_stacks):
            h = DilatedResStack(self.width, self.depth, self.dilation_growth, causal=self.causal,
                                norm=self.norm, act=self.act)(h)
        return Conv1D(3, 3, causal=self.causal)(h)
