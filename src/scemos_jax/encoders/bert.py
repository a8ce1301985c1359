"""BERT encoder (post-LN) in Flax Linen, loading Hugging Face `BertModel` checkpoints.

`module.apply({"params": params}, input_ids, attention_mask, token_type_ids=None)` with int32
(B, L) inputs returns the last hidden state (B, L, D) float32. Honoured from config.json:
hidden_size, num_hidden_layers, num_attention_heads, intermediate_size, hidden_act, layer_norm_eps,
vocab_size, max_position_embeddings, type_vocab_size, position_embedding_type ("absolute" only).
Dropout is off: the encoder is frozen.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import flax.linen as nn
import jax
import jax.numpy as jnp

from scemos_jax.encoders.activations import activation
from scemos_jax.encoders.attention import dot_product_attention
from scemos_jax.encoders.checkpoint import Rule, TensorReader, config_value, map_checkpoint, read_config
from scemos_jax.errors import DataError

HP = "highest"


@dataclass(frozen=True)
class BertSettings:
    """The computation-relevant fields of a BERT config.json."""

    vocab_size: int
    hidden_size: int
    num_layers: int
    num_heads: int
    intermediate_size: int
    hidden_act: str = "gelu"
    layer_norm_eps: float = 1e-12
    max_position_embeddings: int = 512
    type_vocab_size: int = 2

    @classmethod
    def from_config(cls, config: dict, source: str | Path = "config.json") -> "BertSettings":
        kind = config.get("position_embedding_type", "absolute")
        if kind != "absolute":
            raise DataError(f"{source}: position_embedding_type {kind!r} is not supported (only 'absolute')")
        settings = cls(
            vocab_size=int(config_value(config, "vocab_size", source=source)),
            hidden_size=int(config_value(config, "hidden_size", source=source)),
            num_layers=int(config_value(config, "num_hidden_layers", source=source)),
            num_heads=int(config_value(config, "num_attention_heads", source=source)),
            intermediate_size=int(config_value(config, "intermediate_size", source=source)),
            hidden_act=str(config.get("hidden_act", "gelu")),
            layer_norm_eps=float(config.get("layer_norm_eps", 1e-12)),
            max_position_embeddings=int(config.get("max_position_embeddings", 512)),
            type_vocab_size=int(config.get("type_vocab_size", 2)),
        )
        activation(settings.hidden_act, str(source))
        if settings.hidden_size % settings.num_heads:
            raise DataError(f"{source}: hidden_size {settings.hidden_size} is not divisible by {settings.num_heads} heads")
        return settings


class BertLayer(nn.Module):
    settings: BertSettings

    @nn.compact
    def __call__(self, x: jnp.ndarray, mask: jnp.ndarray) -> jnp.ndarray:
        s = self.settings
        b, length, d = x.shape
        heads = lambda y: y.reshape(b, length, s.num_heads, d // s.num_heads)  # noqa: E731
        q = heads(nn.Dense(d, name="query", precision=HP)(x))
        k = heads(nn.Dense(d, name="key", precision=HP)(x))
        v = heads(nn.Dense(d, name="value", precision=HP)(x))
        att = dot_product_attention(q, k, v, key_mask=mask, scale=(d // s.num_heads) ** -0.5).reshape(b, length, d)
        x = nn.LayerNorm(epsilon=s.layer_norm_eps, name="attention_norm")(x + nn.Dense(d, name="attention_out", precision=HP)(att))
        h = activation(s.hidden_act)(nn.Dense(s.intermediate_size, name="intermediate", precision=HP)(x))
        return nn.LayerNorm(epsilon=s.layer_norm_eps, name="output_norm")(x + nn.Dense(d, name="output", precision=HP)(h))


class BertEncoder(nn.Module):
    """Embeddings + post-LN transformer; returns the last hidden state (B, L, D)."""

    settings: BertSettings

    @nn.compact
    def __call__(self, input_ids: jnp.ndarray, attention_mask: jnp.ndarray | None = None, token_type_ids: jnp.ndarray | None = None) -> jnp.ndarray:
        s = self.settings
        length = input_ids.shape[1]
        if attention_mask is None:
            attention_mask = jnp.ones(input_ids.shape, bool)
        if token_type_ids is None:
            token_type_ids = jnp.zeros(input_ids.shape, jnp.int32)
        x = nn.Embed(s.vocab_size, s.hidden_size, name="word_embeddings")(input_ids)
        x = x + nn.Embed(s.max_position_embeddings, s.hidden_size, name="position_embeddings")(jnp.arange(length)[None])
        x = x + nn.Embed(s.type_vocab_size, s.hidden_size, name="token_type_embeddings")(token_type_ids)
        x = nn.LayerNorm(epsilon=s.layer_norm_eps, name="embeddings_norm")(x)
        mask = attention_mask.astype(bool)
        for i in range(s.num_layers):
            x = BertLayer(s, name=f"layer_{i}")(x, mask)
        return x


def _norm(prefix: str, target: str) -> list[Rule]:
    # old TF-converted checkpoints name LayerNorm parameters gamma/beta
    return [
        Rule(rf"{prefix}\.(?:weight|gamma)", f"{target}/scale"),
        Rule(rf"{prefix}\.(?:bias|beta)", f"{target}/bias"),
    ]


def _dense(prefix: str, target: str) -> list[Rule]:
    return [Rule(rf"{prefix}\.weight", f"{target}/kernel", "linear"), Rule(rf"{prefix}\.bias", f"{target}/bias")]


L = r"encoder\.layer\.(\d+)"
RULES: list[Rule] = [
    Rule(r"embeddings\.word_embeddings\.weight", "word_embeddings/embedding"),
    Rule(r"embeddings\.position_embeddings\.weight", "position_embeddings/embedding"),
    Rule(r"embeddings\.token_type_embeddings\.weight", "token_type_embeddings/embedding"),
    *_norm(r"embeddings\.LayerNorm", "embeddings_norm"),
    *_dense(rf"{L}\.attention\.self\.query", "layer_{0}/query"),
    *_dense(rf"{L}\.attention\.self\.key", "layer_{0}/key"),
    *_dense(rf"{L}\.attention\.self\.value", "layer_{0}/value"),
    *_dense(rf"{L}\.attention\.output\.dense", "layer_{0}/attention_out"),
    *_norm(rf"{L}\.attention\.output\.LayerNorm", "layer_{0}/attention_norm"),
    *_dense(rf"{L}\.intermediate\.dense", "layer_{0}/intermediate"),
    *_dense(rf"{L}\.output\.dense", "layer_{0}/output"),
    *_norm(rf"{L}\.output\.LayerNorm", "layer_{0}/output_norm"),
]
# the pooler and pre-training heads are not part of the last hidden state
IGNORE = [r"pooler\..*", r"cls\..*", r"embeddings\.position_ids"]
PREFIXES = ["bert."]


def load(path: str | Path) -> tuple[BertEncoder, dict]:
    """(module, params) from a Hugging Face BERT checkpoint folder."""
    config = read_config(path)
    module = BertEncoder(BertSettings.from_config(config, Path(path) / "config.json"))
    ids = jnp.zeros((1, 2), jnp.int32)
    expected = jax.eval_shape(lambda: module.init(jax.random.PRNGKey(0), ids, ids > -1))["params"]
    params = map_checkpoint(path, TensorReader(path), RULES, expected, IGNORE, PREFIXES)
    return module, jax.device_put(params)
