"""1D temporal building blocks shared by the tokenizer, the refiner and the evaluator.

All tensors are channels-last: (B, T, C). A causal layer's output at frame t depends only on
inputs at frames <= t (left padding), which the tokenizer's decoder relies on (docs/models.md).

Stream mode (`stream=True` on a causal stack): the layer is fed only the NEWEST frames and each causal
conv keeps its last dilation·(k−1) inputs in the flax collection "cache" (apply with
mutable=["cache"]). A fresh cache is zeros, exactly the causal left padding, so streaming a window
frame by frame from a fresh cache equals running the layer over the whole window, with the same
parameters (stream mode creates none).
"""

from __future__ import annotations

from typing import Callable

import flax.linen as nn
import jax
import jax.numpy as jnp

from scemos_jax.errors import ScemosError

ACTIVATIONS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "silu": nn.silu,
    "relu": nn.relu,
    "gelu": nn.gelu,
}
NORMS = ("layer", "group", "none")


def activation(name: str) -> Callable[[jax.Array], jax.Array]:
    """The activation function called `name` (silu, relu or gelu)."""
    if name not in ACTIVATIONS:
        raise ScemosError(f"unknown activation {name!r}; choose one of {sorted(ACTIVATIONS)}")
    return ACTIVATIONS[name]


class FrameGroupNorm(nn.Module):
    """Group norm over channel groups of each frame separately (never across time, so it stays causal).

    Input (B, T, C) with C divisible by `num_groups`; output the same shape.
    """

    num_groups: int = 32
    epsilon: float = 1e-5

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        channels = x.shape[-1]
        groups = min(self.num_groups, channels)
        if channels % groups:
            raise ScemosError(f"group norm: {channels} channels are not divisible into {groups} groups")
        xg = x.reshape(*x.shape[:-1], groups, channels // groups)
        mean = xg.mean(axis=-1, keepdims=True)
        var = jnp.square(xg - mean).mean(axis=-1, keepdims=True)
        xg = (xg - mean) * jax.lax.rsqrt(var + self.epsilon)
        scale = self.param("scale", nn.initializers.ones, (channels,))
        bias = self.param("bias", nn.initializers.zeros, (channels,))
        return xg.reshape(x.shape) * scale + bias


class Norm(nn.Module):
    """Per-frame normalisation chosen by name: "layer", "group" (per-frame channel groups) or "none"."""

    kind: str = "layer"
    num_groups: int = 32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        if self.kind == "layer":
            return nn.LayerNorm(epsilon=1e-5)(x)
        if self.kind == "group":
            return FrameGroupNorm(self.num_groups)(x)
        if self.kind == "none":
            return x
        raise ScemosError(f"unknown norm {self.kind!r}; choose one of {list(NORMS)}")


class Conv1D(nn.Module):
    """Temporal convolution (B, T, Cin) -> (B, T', features).

    Causal: all padding on the left (dilation·(k−1) frames), so frame t sees frames <= t.
    Non-causal: "same"-style padding split around the centre. With stride s, T' = ceil(T / s) for
    the causal layout and the usual (T + pad − dilation·(k−1) − 1) // s + 1 otherwise.
    stream (causal, stride 1 only): x holds the newest frames; the left padding is the cached
    last inputs instead of zeros (module docstring).
    """

    features: int
    kernel_size: int = 3
    stride: int = 1
    dilation: int = 1
    causal: bool = False
    padding: tuple[int, int] | None = None  # explicit (left, right) padding overrides the default

    @nn.compact
    def __call__(self, x: jax.Array, stream: bool = False) -> jax.Array:
        span = self.dilation * (self.kernel_size - 1)
        if self.padding is not None:
            pad = tuple(self.padding)
        elif self.causal:
            pad = (span, 0)
        else:
            pad = (span // 2, span - span // 2)
        if stream:
            if not self.causal or self.stride != 1 or self.padding is not None:
                raise ScemosError("stream mode needs a causal, stride-1 convolution")
            if span:
                held = self.variable("cache", "inputs", jnp.zeros, (x.shape[0], span, x.shape[-1]), x.dtype)
                x = jnp.concatenate([held.value, x], axis=1)
                held.value = x[:, -span:]
            pad = (0, 0)
        return nn.Conv(
            self.features,
            (self.kernel_size,),
            strides=(self.stride,),
            kernel_dilation=(self.dilation,),
            padding=[pad],
        )(x)


class ResBlock1D(nn.Module):
    """Pre-activation residual unit: x + conv1(act(norm(conv_k,dilated(act(norm(x)))))).  (B,T,C)->(B,T,C)."""

    features: int
    dilation: int = 1
    kernel_size: int = 3
    causal: bool = False
    norm: str = "layer"
    act: str = "silu"
    num_groups: int = 32

    @nn.compact
    def __call__(self, x: jax.Array, stream: bool = False) -> jax.Array:
        f = activation(self.act)
        h = f(Norm(self.norm, self.num_groups)(x))  # per frame: streams as it is
        h = Conv1D(self.features, self.kernel_size, dilation=self.dilation, causal=self.causal)(h, stream)
        h = f(Norm(self.norm, self.num_groups)(h))
        h = Conv1D(self.features, 1, causal=self.causal)(h, stream)
        return x + h


def stack_dilations(depth: int, growth: int, reverse: bool) -> list[int]:
    """Dilations of a residual stack: growth**0 … growth**(depth-1), large to small when `reverse`."""
    dilations = [growth**i for i in range(depth)]
    return dilations[::-1] if reverse else dilations


class DilatedResStack(nn.Module):
    """`depth` residual units with dilations growth**0, growth**1, ... (reversed when `reverse`).

    T2M-GPT's decoder runs the dilations from large to small; the encoder from small to large.
    """

    features: int
    depth: int = 3
    dilation_growth: int = 3
    causal: bool = False
    norm: str = "layer"
    act: str = "silu"
    reverse: bool = False
    num_groups: int = 32

    @nn.compact
    def __call__(self, x: jax.Array, stream: bool = False) -> jax.Array:
        dilations = stack_dilations(self.depth, self.dilation_growth, self.reverse)
        for d in dilations:
            x = ResBlock1D(self.features, d, causal=self.causal, norm=self.norm, act=self.act,
                           num_groups=self.num_groups)(x, stream)
        return x


class Downsample2x(nn.Module):
    """Halve the frame rate with a stride-2 conv of kernel 4: (B, T, C) -> (B, T/2, features).

    Non-causal pads (1, 1) as T2M-GPT does; causal pads (2, 0) so output s sees frames <= 2s+1.
    """

    features: int
    causal: bool = False

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        if x.shape[1] % 2:
            raise ScemosError(f"down-sampling needs an even number of frames, got {x.shape[1]}")
        pad = (2, 0) if self.causal else (1, 1)
        return Conv1D(self.features, 4, stride=2, padding=pad)(x)


class Upsample2x(nn.Module):
    """Double the frame rate: nearest-neighbour repeat then a kernel-3 conv. (B, T, C) -> (B, 2T, features).

    With `causal`, output frames 2s and 2s+1 depend only on inputs <= s, so it streams: n new
    frames -> 2n new frames.
    """

    features: int
    causal: bool = False

    @nn.compact
    def __call__(self, x: jax.Array, stream: bool = False) -> jax.Array:
        x = jnp.repeat(x, 2, axis=1)
        return Conv1D(self.features, 3, causal=self.causal)(x, stream)
