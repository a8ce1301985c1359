"""Checkpoint folders: sharded indices, bf16, and every kind of mismatch named in one error."""

import json
import os
import shutil

os.environ.setdefault("TRANSFORMERS_VERBOSITY", "error")

import jax
import numpy as np
import pytest
import torch
from safetensors.numpy import load_file, save_file
from transformers import BertConfig, BertModel

from scemos_jax.encoders import bert, t5
from scemos_jax.encoders.checkpoint import TensorReader, weights_hash
from scemos_jax.errors import DataError


@pytest.fixture(scope="session")
def small_bert(tmp_path_factory):
    torch.manual_seed(5)
    cfg = BertConfig(hidden_size=32, num_hidden_layers=2, num_attention_heads=4, intermediate_size=64, vocab_size=100, max_position_embeddings=16)
    model = BertModel(cfg).eval()
    folder = tmp_path_factory.mktemp("bert-single")
    model.save_pretrained(folder, safe_serialization=True)
    return model, folder


def _copy(src, dst):
    shutil.copytree(src, dst)
    return dst


def test_sharded_index_loads_same_params(small_bert, tmp_path):
    model, folder = small_bert
    sharded = tmp_path / "sharded"
    model.save_pretrained(sharded, safe_serialization=True, max_shard_size="20KB")
    assert (sharded / "model.safetensors.index.json").is_file() and not (sharded / "model.safetensors").exists()
    _, a = bert.load(folder)
    _, b = bert.load(sharded)
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert len(weights_hash(sharded)) == 64


def test_bf16_weights_are_read(small_bert, tmp_path):
    _, folder = small_bert
    target = _copy(folder, tmp_path / "bf16")
    tensors = load_file(str(folder / "model.safetensors"))
    tensors = {k: torch.from_numpy(v).to(torch.bfloat16) if v.dtype == np.float32 else torch.from_numpy(v) for k, v in tensors.items()}
    from safetensors.torch import save_file as save_torch

    save_torch(tensors, str(target / "model.safetensors"))
    value = TensorReader(target).get("embeddings.word_embeddings.weight")
    assert value.dtype == np.float32
    np.testing.assert_allclose(value, tensors["embeddings.word_embeddings.weight"].float().numpy())


def test_wrong_width_names_key_and_shapes(small_bert, tmp_path):
    _, folder = small_bert
    target = _copy(folder, tmp_path / "wide")
    config = json.loads((target / "config.json").read_text())
    config["hidden_size"] = 48
    (target / "config.json").write_text(json.dumps(config))
    with pytest.raises(DataError) as err:
        bert.load(target)
    text = str(err.value)
    assert str(target) in text
    assert "embeddings.word_embeddings.weight: checkpoint [100, 32]" in text
    assert "expects [100, 48]" in text
    assert text.count("wrong shape") > 10  # every mismatch is listed, not just the first


def test_missing_and_unexpected_keys_listed(small_bert, tmp_path):
    _, folder = small_bert
    target = _copy(folder, tmp_path / "edited")
    tensors = load_file(str(folder / "model.safetensors"))
    del tensors["encoder.layer.1.output.dense.weight"]
    tensors["encoder.layer.0.surprise.weight"] = np.zeros((2, 2), np.float32)
    save_file(tensors, str(target / "model.safetensors"))
    with pytest.raises(DataError) as err:
        bert.load(target)
    text = str(err.value)
    assert "missing parameter layer_1/output/kernel [64, 32]" in text
    assert "unexpected key encoder.layer.0.surprise.weight [2, 2]" in text


def test_missing_folder_and_files(tmp_path, small_bert):
    with pytest.raises(DataError, match="does not exist"):
        t5.load(tmp_path / "nowhere")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DataError, match="config.json"):
        bert.load(empty)
    (empty / "config.json").write_text(json.dumps({"model_type": "bert"}))
    with pytest.raises(DataError, match="model.safetensors"):
        bert.load(empty)
    _, folder = small_bert
    broken = _copy(folder, tmp_path / "broken-index")
    (broken / "model.safetensors").unlink()
    (broken / "model.safetensors.index.json").write_text(json.dumps({"weight_map": {"a": "model-00001-of-00002.safetensors"}}))
    with pytest.raises(DataError, match="model-00001-of-00002.safetensors"):
        bert.load(broken)


def test_bad_config_field(small_bert, tmp_path):
    _, folder = small_bert
    target = _copy(folder, tmp_path / "act")
    config = json.loads((target / "config.json").read_text())
    config["hidden_act"] = "mystery"
    (target / "config.json").write_text(json.dumps(config))
    with pytest.raises(DataError, match="mystery"):
        bert.load(target)
    (target / "config.json").write_text("{not json")
    with pytest.raises(DataError, match="cannot parse"):
        bert.load(target)


def test_weights_hash_is_sha256_of_files(small_bert):
    import hashlib

    _, folder = small_bert
    assert weights_hash(folder) == hashlib.sha256((folder / "model.safetensors").read_bytes()).hexdigest()
