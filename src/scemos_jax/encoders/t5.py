"""T5 encoder stack in Flax Linen, loading Hugging Face T5 / flan-T5 checkpoints (encoder half).

`module.apply({"params": params}, input_ids, attention_mask)` with int32 (B, L) inputs returns
the last hidden state (B, L, D) float32 after the final RMS norm. Honoured from config.json: d_model,
d_kv, d_ff, num_layers, num_heads, vocab_size, layer_norm_epsilon, feed_forward_proj ("relu",
"gated-gelu" = gelu_new with tanh, "gated-<act>", "<act>"), relative_attention_num_buckets,
relative_attention_max_distance. As in T5: no 1/sqrt(d) attention scaling, the relative position
bias lives in the first layer and is shared by all layers, pre-norm residual blocks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from scemos_jax.encoders.activations import activation
from scemos_jax.encoders.attention import dot_product_attention
from scemos_jax.encoders.checkpoint import Rule, TensorReader, config_value, map_checkpoint, read_config
from scemos_jax.errors import DataError

HP = "highest"


@dataclass(frozen=True)
class T5Settings:
    """The computation-relevant fields of a T5 config.json."""

    vocab_size: int
    d_model: int
    d_kv: int
    d_ff: int
    num_layers: int
    num_heads: int
    act: str = "relu"
    gated: bool = False
    layer_norm_epsilon: float = 1e-6
    num_buckets: int = 32
    max_distance: int = 128

    @classmethod
    def from_config(cls, config: dict, source: str | Path = "config.json") -> "T5Settings":
        proj = str(config.get("feed_forward_proj", "relu"))
        parts = proj.split("-")
        if len(parts) > 2 or (len(parts) == 2 and parts[0] != "gated"):
            raise DataError(f"{source}: feed_forward_proj {proj!r} is not '<act>' or 'gated-<act>'")
        # transformers maps "gated-gelu" to the tanh approximation for backward compatibility
        act = "gelu_new" if proj == "gated-gelu" else parts[-1]
        activation(act, str(source))
        return cls(
            vocab_size=int(config_value(config, "vocab_size", source=source)),
            d_model=int(config_value(config, "d_model", source=source)),
            d_kv=int(config_value(config, "d_kv", source=source)),
            d_ff=int(config_value(config, "d_ff", source=source)),
            num_layers=int(config_value(config, "num_layers", source=source)),
            num_heads=int(config_value(config, "num_heads", source=source)),
            act=act,
            gated=len(parts) == 2,
            layer_norm_epsilon=float(config.get("layer_norm_epsilon", 1e-6)),
            num_buckets=int(config.get("relative_attention_num_buckets", 32)),
            max_distance=int(config.get("relative_attention_max_distance", 128)),
        )


def relative_position_buckets(query_length: int, key_length: int, num_buckets: int, max_distance: int) -> np.ndarray:
    """Bidirectional T5 buckets (Lq, Lk) int32 for relative position key - query (static numpy)."""
    rel = np.arange(key_length)[None, :] - np.arange(query_length)[:, None]
    half = num_buckets // 2
    buckets = (rel > 0).astype(np.int64) * half
    rel = np.abs(rel)
    max_exact = half // 2
    with np.errstate(divide="ignore", invalid="ignore"):
        # float32 log as the reference computes it, so bucket edges fall identically
        large = np.log(rel.astype(np.float32) / np.float32(max_exact)) / np.float32(math.log(max_distance / max_exact))
        large = max_exact + (large * np.float32(half - max_exact)).astype(np.int64)
    large = np.minimum(large, half - 1)
    return (buckets + np.where(rel < max_exact, rel, large)).astype(np.int32)


class T5RMSNorm(nn.Module):
    """T5's layer norm: scale only, no mean subtraction."""

    epsilon: float

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        scale = self.param("scale", nn.initializers.ones, (x.shape[-1],))
        variance = jnp.mean(jnp.square(x.astype(jnp.float32)), axis=-1, keepdims=True)
        return scale * (x * jax.lax.rsqrt(variance + self.epsilon))


class T5Block(nn.Module):
    settings: T5Settings

    @nn.compact
    def __call__(self, x: jnp.ndarray, mask: jnp.ndarray, bias: jnp.ndarray) -> jnp.ndarray:
        s = self.settings
        b, length, _ = x.shape
        inner = s.num_heads * s.d_kv
        h = T5RMSNorm(s.layer_norm_epsilon, name="attention_norm")(x)
        dense = lambda n, name: nn.Dense(n, use_bias=False, name=name, precision=HP)  # noqa: E731
        q, k, v = (dense(inner, n)(h).reshape(b, length, s.num_heads, s.d_kv) for n in ("q", "k", "v"))
        att = dot_product_attention(q, k, v, key_mask=mask, bias=bias, scale=1.0)
        x = x + dense(s.d_model, "o")(att.reshape(b, length, inner))
        h = T5RMSNorm(s.layer_norm_epsilon, name="ff_norm")(x)
        act = activation(s.act)
        if s.gated:
            h = act(dense(s.d_ff, "wi_0")(h)) * dense(s.d_ff, "wi_1")(h)
        else:
            h = act(dense(s.d_ff, "wi")(h))
        return x + dense(s.d_model, "wo")(h)


class T5Encoder(nn.Module):
    """Token embedding + T5 encoder blocks + final RMS norm; returns (B, L, d_model)."""

    settings: T5Settings

    @nn.compact
    def __call__(self, input_ids: jnp.ndarray, attention_mask: jnp.ndarray | None = None) -> jnp.ndarray:
        s = self.settings
        length = input_ids.shape[1]
        if attention_mask is None:
            attention_mask = jnp.ones(input_ids.shape, bool)
        x = nn.Embed(s.vocab_size, s.d_model, name="shared")(input_ids)
        buckets = relative_position_buckets(length, length, s.num_buckets, s.max_distance)
        table = nn.Embed(s.num_buckets, s.num_heads, name="relative_attention_bias")
        bias = jnp.transpose(table(jnp.asarray(buckets)), (2, 0, 1))[None]  # (1, H, L, L)
        mask = attention_mask.astype(bool)
        for i in range(s.num_layers):
            x = T5Block(s, name=f"block_{i}")(x, mask, bias)
        return T5RMSNorm(s.layer_norm_epsilon, name="final_layer_norm")(x)


def _linear(key: str, target: str) -> Rule:
    return Rule(key + r"\.weight", target + "/kernel", "linear")


B = r"encoder\.block\.(\d+)\.layer"
RULES: list[Rule] = [
    Rule(r"shared\.weight", "shared/embedding"),
    Rule(r"encoder\.embed_tokens\.weight", "shared/embedding"),
    Rule(rf"encoder\.block\.0\.layer\.0\.SelfAttention\.relative_attention_bias\.weight", "relative_attention_bias/embedding"),
    *[_linear(rf"{B}\.0\.SelfAttention\.{n}", "block_{0}/" + n) for n in ("q", "k", "v", "o")],
    Rule(rf"{B}\.0\.layer_norm\.weight", "block_{0}/attention_norm/scale"),
    *[_linear(rf"{B}\.1\.DenseReluDense\.{n}", "block_{0}/" + n) for n in ("wi", "wi_0", "wi_1", "wo")],
    Rule(rf"{B}\.1\.layer_norm\.weight", "block_{0}/ff_norm/scale"),
    Rule(r"encoder\.final_layer_norm\.weight", "final_layer_norm/scale"),
]
# a full T5ForConditionalGeneration checkpoint also carries the decoder and the LM head
IGNORE = [r"decoder\..*", r"lm_head\..*"]


def load(path: str | Path) -> tuple[T5Encoder, dict]:
    """(module, params) from a Hugging Face T5 checkpoint folder (encoder-only or full model)."""
    config = read_config(path)
    module = T5Encoder(T5Settings.from_config(config, Path(path) / "config.json"))
    ids = jnp.zeros((1, 2), jnp.int32)
    expected = jax.eval_shape(lambda: module.init(jax.random.PRNGKey(0), ids, ids > -1))["params"]
    params = map_checkpoint(path, TensorReader(path), RULES, expected, IGNORE)
    return module, jax.device_put(params)
