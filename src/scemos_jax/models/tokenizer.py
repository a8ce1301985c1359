"""The geometry-grounded motion tokenizer: a conditional VQ-VAE over 263-d motion features.

encoder  (B, T, 263) -> (B, T/4, code_dim)          T = 80 frames -> 20 tokens (two ×2 stages)
quantiser                -> codes (B, T/4) int32, z_q (B, T/4, code_dim)
decoder  (z_q, scene per token) -> (B, T, 263)      token t -> frames 4t .. 4t+3

The decoder is causal in time by default: the frames of token t depend only on the codes and scene
inputs of tokens <= t, so decoding token by token equals decoding the window (`decode_token`, or
`decode_stream`: the same decoder in stream mode, carrying its causal convs' last inputs).
Scene input per token: (B, n, g, g) height maps or (B, n, g, g, g) occupancies, already aligned by
the batch (map t = the map at the last frame of token t−1; token 0: the first frame).
"""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from scemos_jax.errors import ScemosError
from scemos_jax.models.fusion import SceneFusion, scene_form
from scemos_jax.models.layers import Conv1D, DilatedResStack, Downsample2x, Upsample2x, activation
from scemos_jax.models.quantizer import VectorQuantizer
from scemos_jax.models.scene_encoders import GRID_SIZES, SceneEncoder, check_scene_input
from scemos_jax.motion.layout import FEATURE_DIM


class MotionEncoder(nn.Module):
    """(B, T, input_dim) -> (B, T / 2**down_t, code_dim): conv, [stride-2 conv, dilated stack] × down_t, conv."""

    width: int = 512
    code_dim: int = 512
    down_t: int = 2
    depth: int = 3
    dilation_growth: int = 3
    norm: str = "layer"
    act: str = "silu"
    causal: bool = False

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        f = activation(self.act)
        h = f(Conv1D(self.width, 3, causal=self.causal)(x))
        for _ in range(self.down_t):
            h = Downsample2x(self.width, causal=self.causal)(h)
            h = DilatedResStack(self.width, self.depth, self.dilation_growth, causal=self.causal,
                                norm=self.norm, act=self.act)(h)
        return Conv1D(self.code_dim, 3, causal=self.causal)(h)


class MotionDecoder(nn.Module):
    """(B, n, code_dim) + per-token scene code -> (B, n · 2**down_t, output_dim).

    conv_in, scene fusion at the token rate, [dilated stack (large to small dilations), ×2 upsample]
    × down_t, conv, conv_out. Causal convs when `causal`. stream (causal only): z and scene_code
    are the NEWEST token(s) of a window and the convs carry their last inputs in "cache"
    (models/layers.py); the fusion acts per token, so it needs no state.
    """

    width: int = 512
    output_dim: int = FEATURE_DIM
    down_t: int = 2
    depth: int = 3
    dilation_growth: int = 3
    norm: str = "layer"
    act: str = "silu"
    causal: bool = True
    fusion: str = "concat"
    fusion_heads: int = 4

    @nn.compact
    def __call__(self, z: jax.Array, scene_code: jax.Array | None, stream: bool = False) -> jax.Array:
        f = activation(self.act)
        h = f(Conv1D(self.width, 3, causal=self.causal)(z, stream))
        h = SceneFusion(self.fusion, self.fusion_heads)(h, scene_code)
        for _ in range(self.down_t):
            h = DilatedResStack(self.width, self.depth, self.dilation_growth, causal=self.causal,
                                norm=self.norm, act=self.act, reverse=True)(h, stream)
            h = Upsample2x(self.width, causal=self.causal)(h, stream)
        h = f(Conv1D(self.width, 3, causal=self.causal)(h, stream))
        return Conv1D(self.output_dim, 3, causal=self.causal)(h, stream)


class MotionVQVAE(nn.Module):
    """Conditional VQ-VAE; every hyper-parameter is a field so configs choose them (docs/models.md)."""

    input_dim: int = FEATURE_DIM
    width: int = 512
    code_dim: int = 512
    codebook_size: int = 1024
    down_t: int = 2
    depth: int = 3
    dilation_growth: int = 3
    norm: str = "layer"
    act: str = "silu"
    causal: bool = True                 # the decoder; False is the non-causal ablation
    encoder_causal: bool = False
    ema_decay: float = 0.99
    dead_fraction: float = 0.02          # of the uniform share Σc / K (models/quantizer.py)
    scene_repr: str = "heightmap"       # heightmap | voxel | none
    scene_fusion: str = "concat"        # concat | film | cross_attention
    scene_grid: int = 32
    scene_proj_dim: int = 0             # concat/film: 0 = raw flattened map (heightmap), else a Dense
    scene_cell_dim: int = 128           # cross_attention: cell embedding width
    scene_cell_patch: int = 1           # cross_attention: height-map patch size per cell
    scene_voxel_widths: tuple[int, ...] = (16, 32, 64)
    fusion_heads: int = 4

    def setup(self):
        if self.scene_grid not in GRID_SIZES:
            raise ScemosError(f"scene.grid must be one of {GRID_SIZES}, got {self.scene_grid}")
        self.encoder = MotionEncoder(self.width, self.code_dim, self.down_t, self.depth,
                                     self.dilation_growth, self.norm, self.act, self.encoder_causal)
        self.quantizer = VectorQuantizer(self.codebook_size, self.code_dim, self.ema_decay,
                                         dead_fraction=self.dead_fraction)
        self.scene_encoder = SceneEncoder(self.scene_repr, scene_form(self.scene_fusion),
                                          self.scene_proj_dim, cell_dim=self.scene_cell_dim,
                                          cell_patch=self.scene_cell_patch,
                                          voxel_widths=tuple(self.scene_voxel_widths))
        self.decoder = MotionDecoder(self.width, self.input_dim, self.down_t, self.depth,
                                     self.dilation_growth, self.norm, self.act, self.causal,
                                     self.scene_fusion, self.fusion_heads)

    @property
    def frames_per_token(self) -> int:
        return 2**self.down_t

    def _check_motion(self, x: jax.Array) -> None:
        if x.ndim != 3 or x.shape[-1] != self.input_dim:
            raise ScemosError(f"motion must be (B, T, {self.input_dim}), got {tuple(x.shape)}")
        if x.shape[1] % self.frames_per_token:
            raise ScemosError(f"motion length {x.shape[1]} is not a multiple of {self.frames_per_token}")

    def _token_mask(self, mask: jax.Array | None) -> jax.Array | None:
        # A token counts when its first frame is valid (windows are right-padded).
        return None if mask is None else mask[:, :: self.frames_per_token]

    def encode(self, x: jax.Array, mask: jax.Array | None = None,
               train: bool = False) -> tuple[jax.Array, jax.Array]:
        """Motion (B, T, 263) -> (codes (B, T/4) int32, z_q (B, T/4, code_dim) straight-through)."""
        self._check_motion(x)
        z_q, codes, _ = self.quantizer(self.encoder(x), self._token_mask(mask), train=train)
        return codes, z_q

    def decode(self, codes_or_zq: jax.Array, scene: jax.Array | None = None, stream: bool = False) -> jax.Array:
        """Codes (B, n) int or latents (B, n, code_dim), scene per token -> motion (B, 4n, 263).

        stream: the n tokens are the NEXT ones of a window whose earlier tokens the "cache"
        collection holds (apply with mutable=["cache"]; no cache = the window's start); equals the
        matching frames of decoding the whole window. Use `decode_stream`.
        """
        if stream and not self.causal:
            raise ScemosError("streaming decoding needs a causal decoder (causal=True)")
        if stream and not self.is_mutable_collection("cache"):
            raise ScemosError('streaming decoding updates the "cache" collection: apply with mutable=["cache"]')
        z = (self.quantizer.lookup(codes_or_zq) if jnp.issubdtype(codes_or_zq.dtype, jnp.integer)
             else codes_or_zq)
        check_scene_input(scene, self.scene_repr, self.scene_grid, z.shape[1])
        return self.decoder(z, self.scene_encoder(scene), stream)

    def decode_token(self, codes_or_zq: jax.Array, scene: jax.Array | None, t: jax.Array | int) -> jax.Array:
        """The 4 frames of token t (B, 4, 263), decoding a fixed-size window of codes.

        Entries after t may hold anything (padding): the causal decoder never reads them, so this
        equals decode(...)[:, 4t:4t+4] of the full window, with one compiled shape for every t.
        """
        if not self.causal:
            raise ScemosError("decode_token needs a causal decoder (causal=True)")
        out = self.decode(codes_or_zq, scene)
        k = self.frames_per_token
        return jax.lax.dynamic_slice_in_dim(out, jnp.asarray(t, jnp.int32) * k, k, axis=1)

    def __call__(self, x: jax.Array, scene: jax.Array | None = None, mask: jax.Array | None = None,
                 train: bool = False) -> tuple[jax.Array, dict[str, Any]]:
        """Reconstruct motion: (B, T, 263) -> ((B, T, 263), aux {"codes", "commit_loss", "perplexity", "usage"})."""
        self._check_motion(x)
        check_scene_input(scene, self.scene_repr, self.scene_grid, x.shape[1] // self.frames_per_token)
        z_q, codes, aux = self.quantizer(self.encoder(x), self._token_mask(mask), train=train)
        recon = self.decoder(z_q, self.scene_encoder(scene))
        return recon, {**aux, "codes": codes}


def decode_stream(model: MotionVQVAE, variables: Any, codes_or_zq: jax.Array, scene: jax.Array | None,
                  cache: Any = None) -> tuple[jax.Array, Any]:
    """Decode the NEXT token(s) of a window: codes (B, n) or latents (B, n, code_dim) with their scene
    (B, n, ...) -> (frames (B, 4n, 263), the new cache). cache: the one the previous call returned, or
    None at the window's start. One token costs 1/W of a W-token window decode (causal decoder only).
    """
    if cache is not None:
        variables = {**variables, "cache": cache}
    frames, state = model.apply(variables, codes_or_zq, scene, True, method=MotionVQVAE.decode, mutable=["cache"])
    return frames, state["cache"]
