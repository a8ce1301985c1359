"""DINOv2 vision transformer in Flax Linen, loading Hugging Face `Dinov2Model` and
`Dinov2WithRegistersModel` checkpoints.

`module.apply({"params": params}, pixel_values)` with NHWC float32 images (B, H, W, 3), already
ImageNet-normalised, returns the last hidden state after the final layer norm:
(B, 1 + R + P, D) = [CLS, R register tokens, P = (H // p) * (W // p) patch tokens in row-major order].
Position embeddings are interpolated for other sizes exactly as the installed transformers does:
torch bicubic, align_corners=False, `size=` (no offset) and, for the registers model, antialiasing.
`interpolate_offset` > 0 reproduces the original facebookresearch code's `scale_factor=(n + 0.1) / N`.
Honoured from config.json: hidden_size, num_hidden_layers, num_attention_heads, patch_size,
image_size, num_channels, mlp_ratio, hidden_act, layer_norm_eps, layerscale_value (as a loaded
parameter), qkv_bias, use_swiglu_ffn, num_register_tokens.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import flax.linen as nn
import jax
import jax.numpy as jnp

from scemos_jax.encoders.activations import activation
from scemos_jax.encoders.attention import dot_product_attention
from scemos_jax.encoders.bicubic import resize_bicubic
from scemos_jax.encoders.checkpoint import Rule, TensorReader, config_value, map_checkpoint, read_config
from scemos_jax.errors import DataError, ScemosError

HP = "highest"


@dataclass(frozen=True)
class Dinov2Settings:
    """The computation-relevant fields of a DINOv2 config.json."""

    hidden_size: int
    num_layers: int
    num_heads: int
    patch_size: int
    image_size: int
    num_channels: int = 3
    mlp_ratio: float = 4.0
    hidden_act: str = "gelu"
    layer_norm_eps: float = 1e-6
    qkv_bias: bool = True
    use_swiglu_ffn: bool = False
    num_register_tokens: int = 0
    interpolate_antialias: bool = False
    interpolate_offset: float = 0.0

    @classmethod
    def from_config(cls, config: dict, source: str | Path = "config.json") -> "Dinov2Settings":
        model_type = config.get("model_type", "dinov2")
        if model_type not in ("dinov2", "dinov2_with_registers"):
            raise DataError(f"{source}: model_type {model_type!r} is not a DINOv2 model")
        registers = int(config.get("num_register_tokens", 0)) if model_type == "dinov2_with_registers" else 0
        settings = cls(
            hidden_size=int(config_value(config, "hidden_size", source=source)),
            num_layers=int(config_value(config, "num_hidden_layers", source=source)),
            num_heads=int(config_value(config, "num_attention_heads", source=source)),
            patch_size=int(config_value(config, "patch_size", source=source)),
            image_size=int(config_value(config, "image_size", source=source)),
            num_channels=int(config.get("num_channels", 3)),
            mlp_ratio=float(config.get("mlp_ratio", 4.0)),
            hidden_act=str(config.get("hidden_act", "gelu")),
            layer_norm_eps=float(config.get("layer_norm_eps", 1e-6)),
            qkv_bias=bool(config.get("qkv_bias", True)),
            use_swiglu_ffn=bool(config.get("use_swiglu_ffn", False)),
            num_register_tokens=registers,
            # transformers' Dinov2WithRegisters interpolates with antialias=True, Dinov2 without
            interpolate_antialias=model_type == "dinov2_with_registers",
        )
        activation(settings.hidden_act, str(source))
        if settings.hidden_size % settings.num_heads:
            raise DataError(f"{source}: hidden_size {settings.hidden_size} is not divisible by {settings.num_heads} heads")
        return settings

    @property
    def mlp_hidden(self) -> int:
        hidden = int(self.hidden_size * self.mlp_ratio)
        if self.use_swiglu_ffn:
            # two thirds of the MLP width, rounded up to a multiple of 8, as the reference does
            hidden = (int(hidden * 2 / 3) + 7) // 8 * 8
        return hidden


def interpolate_position_embeddings(table: jnp.ndarray, grid_h: int, grid_w: int, settings: Dinov2Settings) -> jnp.ndarray:
    """Patch position embeddings (N, D) of a square n×n grid -> (grid_h * grid_w, D)."""
    n = int(round(math.sqrt(table.shape[0])))
    grid = table.reshape(n, n, table.shape[-1])
    if settings.interpolate_offset > 0:
        factor = ((grid_h + settings.interpolate_offset) / n, (grid_w + settings.interpolate_offset) / n)
        out = resize_bicubic(grid, scale_factor=factor, antialias=settings.interpolate_antialias)
    else:
        out = resize_bicubic(grid, size=(grid_h, grid_w), antialias=settings.interpolate_antialias)
    return out.reshape(-1, table.shape[-1])


class Dinov2Layer(nn.Module):
    settings: Dinov2Settings

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        s = self.settings
        b, length, d = x.shape
        head = d // s.num_heads
        h = nn.LayerNorm(epsilon=s.layer_norm_eps, name="norm1")(x)
        q, k, v = (
            nn.Dense(d, use_bias=s.qkv_bias, name=n, precision=HP)(h).reshape(b, length, s.num_heads, head)
            for n in ("query", "key", "value")
        )
        att = dot_product_attention(q, k, v, scale=head**-0.5).reshape(b, length, d)
        att = nn.Dense(d, name="attention_out", precision=HP)(att)
        x = x + att * self.param("layer_scale1", nn.initializers.ones, (d,))
        h = nn.LayerNorm(epsilon=s.layer_norm_eps, name="norm2")(x)
        if s.use_swiglu_ffn:
            gate, up = jnp.split(nn.Dense(2 * s.mlp_hidden, name="weights_in", precision=HP)(h), 2, axis=-1)
            h = nn.Dense(d, name="weights_out", precision=HP)(jax.nn.silu(gate) * up)
        else:
            h = activation(s.hidden_act)(nn.Dense(s.mlp_hidden, name="fc1", precision=HP)(h))
            h = nn.Dense(d, name="fc2", precision=HP)(h)
        return x + h * self.param("layer_scale2", nn.initializers.ones, (d,))


class Dinov2Encoder(nn.Module):
    """Patch embedding, CLS (+ registers) tokens, position embeddings, ViT blocks, final layer norm."""

    settings: Dinov2Settings

    @nn.compact
    def __call__(self, pixel_values: jnp.ndarray) -> jnp.ndarray:
        s = self.settings
        if pixel_values.ndim != 4 or pixel_values.shape[-1] != s.num_channels:
            raise ScemosError(f"DINOv2 expects NHWC images with {s.num_channels} channels, got shape {tuple(pixel_values.shape)}")
        b, height, width, _ = pixel_values.shape
        if height < s.patch_size or width < s.patch_size:
            raise ScemosError(f"DINOv2 images must be at least {s.patch_size} px, got {height}x{width}")
        d = s.hidden_size
        p = s.patch_size
        patches = nn.Conv(d, (p, p), strides=(p, p), padding="VALID", name="patch_embeddings", precision=HP)(pixel_values)
        grid_h, grid_w = patches.shape[1], patches.shape[2]
        patches = patches.reshape(b, grid_h * grid_w, d)
        n_positions = (s.image_size // p) ** 2
        cls = self.param("cls_token", nn.initializers.zeros, (1, 1, d))
        table = self.param("position_embeddings", nn.initializers.zeros, (1, 1 + n_positions, d))
        if grid_h * grid_w == n_positions and height == width:
            patch_pos = table[0, 1:]
        else:
            patch_pos = interpolate_position_embeddings(table[0, 1:], grid_h, grid_w, s)
        tokens = [jnp.broadcast_to(cls + table[:, :1], (b, 1, d))]
        if s.num_register_tokens:
            registers = self.param("register_tokens", nn.initializers.zeros, (1, s.num_register_tokens, d))
            tokens.append(jnp.broadcast_to(registers, (b, s.num_register_tokens, d)))
        tokens.append(patches + patch_pos[None])
        x = jnp.concatenate(tokens, axis=1)
        for i in range(s.num_layers):
            x = Dinov2Layer(s, name=f"layer_{i}")(x)
        return nn.LayerNorm(epsilon=s.layer_norm_eps, name="layernorm")(x)


def _dense(key: str, target: str) -> list[Rule]:
    return [Rule(key + r"\.weight", target + "/kernel", "linear"), Rule(key + r"\.bias", target + "/bias")]


L = r"encoder\.layer\.(\d+)"
RULES: list[Rule] = [
    Rule(r"embeddings\.cls_token", "cls_token"),
    Rule(r"embeddings\.position_embeddings", "position_embeddings"),
    Rule(r"embeddings\.register_tokens", "register_tokens"),
    Rule(r"embeddings\.patch_embeddings\.projection\.weight", "patch_embeddings/kernel", "conv"),
    Rule(r"embeddings\.patch_embeddings\.projection\.bias", "patch_embeddings/bias"),
    *[r for n in ("query", "key", "value") for r in _dense(rf"{L}\.attention\.attention\.{n}", "layer_{0}/" + n)],
    *_dense(rf"{L}\.attention\.output\.dense", "layer_{0}/attention_out"),
    Rule(rf"{L}\.layer_scale1\.lambda1", "layer_{0}/layer_scale1"),
    Rule(rf"{L}\.layer_scale2\.lambda1", "layer_{0}/layer_scale2"),
    Rule(rf"{L}\.norm1\.weight", "layer_{0}/norm1/scale"),
    Rule(rf"{L}\.norm1\.bias", "layer_{0}/norm1/bias"),
    Rule(rf"{L}\.norm2\.weight", "layer_{0}/norm2/scale"),
    Rule(rf"{L}\.norm2\.bias", "layer_{0}/norm2/bias"),
    *[r for n in ("fc1", "fc2", "weights_in", "weights_out") for r in _dense(rf"{L}\.mlp\.{n}", "layer_{0}/" + n)],
    Rule(r"layernorm\.weight", "layernorm/scale"),
    Rule(r"layernorm\.bias", "layernorm/bias"),
]
# the mask token only serves masked-image pre-training
IGNORE = [r"embeddings\.mask_token", r"classifier\..*"]
PREFIXES = ["dinov2.", "dinov2_with_registers."]


def load(path: str | Path) -> tuple[Dinov2Encoder, dict]:
    """(module, params) from a Hugging Face DINOv2 checkpoint folder."""
    config = read_config(path)
    settings = Dinov2Settings.from_config(config, Path(path) / "config.json")
    module = Dinov2Encoder(settings)
    size = settings.image_size
    image = jnp.zeros((1, size, size, settings.num_channels), jnp.float32)
    expected = jax.eval_shape(lambda: module.init(jax.random.PRNGKey(0), image))["params"]
    params = map_checkpoint(path, TensorReader(path), RULES, expected, IGNORE, PREFIXES)
    return module, jax.device_put(params)
