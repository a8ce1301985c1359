"""Flax T5 and BERT encoders against transformers (torch CPU) on small random checkpoints."""

import os

os.environ.setdefault("TRANSFORMERS_VERBOSITY", "error")

import jax
import numpy as np
import pytest
import torch
from transformers import BertConfig, BertModel, T5Config, T5EncoderModel

from scemos_jax.encoders import bert, t5

LENGTH = 11


def _save(model, folder):
    torch.manual_seed(0)
    model.eval().save_pretrained(folder, safe_serialization=True)
    return folder


def _randomise(model, seed):
    """Non-trivial values for parameters that initialise to constants (norm scales)."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in model.named_parameters():
            if "norm" in name.lower():
                p.copy_(1.0 + 0.3 * torch.randn(p.shape, generator=gen))
    return model


@pytest.fixture(scope="session")
def inputs():
    rng = np.random.default_rng(0)
    ids = rng.integers(2, 100, (3, LENGTH)).astype(np.int32)
    mask = np.ones((3, LENGTH), bool)
    mask[1, 7:] = False
    mask[2, 3:] = False
    ids[~mask] = 0
    return ids, mask


T5_VARIANTS = {
    "relu": dict(feed_forward_proj="relu"),
    # few buckets and a short max distance so the logarithmic buckets are exercised at L=11
    "gated-gelu": dict(feed_forward_proj="gated-gelu", relative_attention_num_buckets=8, relative_attention_max_distance=6),
}


@pytest.fixture(scope="session", params=sorted(T5_VARIANTS))
def t5_checkpoint(request, tmp_path_factory):
    torch.manual_seed(1)
    cfg = T5Config(d_model=48, d_kv=16, d_ff=64, num_layers=2, num_heads=3, vocab_size=100, layer_norm_epsilon=1e-5, **T5_VARIANTS[request.param])
    model = _randomise(T5EncoderModel(cfg), 1)
    return model.eval(), _save(model, tmp_path_factory.mktemp(f"t5-{request.param}"))


@pytest.fixture(scope="session")
def bert_checkpoint(tmp_path_factory):
    torch.manual_seed(2)
    cfg = BertConfig(hidden_size=32, num_hidden_layers=2, num_attention_heads=4, intermediate_size=64, vocab_size=100, layer_norm_eps=1e-5, max_position_embeddings=32)
    model = _randomise(BertModel(cfg), 2)
    return model.eval(), _save(model, tmp_path_factory.mktemp("bert"))


def _reference(model, ids, mask):
    with torch.no_grad():
        return model(input_ids=torch.from_numpy(ids).long(), attention_mask=torch.from_numpy(mask).long()).last_hidden_state.numpy()


def _relative_error(out, ref, mask):
    return np.abs(out[mask] - ref[mask]).max() / np.abs(ref[mask]).max()


def test_t5_matches_transformers(t5_checkpoint, inputs):
    model, folder = t5_checkpoint
    ids, mask = inputs
    module, params = t5.load(folder)
    out = np.asarray(jax.jit(module.apply)({"params": params}, ids, mask))
    ref = _reference(model, ids, mask)
    assert out.shape == (3, LENGTH, 48)
    assert _relative_error(out, ref, mask) < 1e-4


def test_t5_buckets_match_transformers():
    from transformers.models.t5.modeling_t5 import T5Attention

    for buckets, distance in [(32, 128), (8, 6), (16, 20)]:
        rel = torch.arange(40)[None, :] - torch.arange(40)[:, None]
        ref = T5Attention._relative_position_bucket(rel, bidirectional=True, num_buckets=buckets, max_distance=distance).numpy()
        np.testing.assert_array_equal(t5.relative_position_buckets(40, 40, buckets, distance), ref)


def test_t5_settings_parse_feed_forward_proj():
    base = dict(vocab_size=10, d_model=8, d_kv=4, d_ff=16, num_layers=1, num_heads=2)
    assert t5.T5Settings.from_config({**base, "feed_forward_proj": "gated-gelu"}).act == "gelu_new"
    assert t5.T5Settings.from_config({**base, "feed_forward_proj": "gated-gelu"}).gated
    assert not t5.T5Settings.from_config({**base, "feed_forward_proj": "relu"}).gated


def test_bert_matches_transformers(bert_checkpoint, inputs):
    model, folder = bert_checkpoint
    ids, mask = inputs
    module, params = bert.load(folder)
    out = np.asarray(jax.jit(module.apply)({"params": params}, ids, mask))
    ref = _reference(model, ids, mask)
    assert out.shape == (3, LENGTH, 32)
    assert _relative_error(out, ref, mask) < 1e-4


def test_bert_padding_does_not_leak(bert_checkpoint, inputs):
    """Changing padded token ids must not change valid positions."""
    _, folder = bert_checkpoint
    ids, mask = inputs
    module, params = bert.load(folder)
    other = ids.copy()
    other[~mask] = 57
    apply = jax.jit(module.apply)
    a = np.asarray(apply({"params": params}, ids, mask))
    b = np.asarray(apply({"params": params}, other, mask))
    np.testing.assert_allclose(a[mask], b[mask], atol=1e-6)
