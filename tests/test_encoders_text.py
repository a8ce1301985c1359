"""Tokenisers and the text encoder, including the real MiniLM weights against transformers' BertModel."""

import os

os.environ.setdefault("TRANSFORMERS_VERBOSITY", "error")

import numpy as np
import pytest
import torch
from transformers import AutoTokenizer, BertModel

from scemos_jax.encoders.text_tokenizer import JsonTokenizer, SentencePieceTokenizer, load_text_tokenizer
from scemos_jax.encoders.text import TextEncoder, load_text_encoder, minilm_path
from scemos_jax.errors import DataError, ScemosError

TEXTS = ["walk to the sofa and sit down", "turn left, then step up onto the low platform near the window"]


@pytest.fixture(scope="session")
def minilm():
    return load_text_encoder("minilm", batch_size=2)


def test_minilm_matches_transformers(minilm):
    feats, mask = minilm.encode(TEXTS, max_length=16)
    tok = AutoTokenizer.from_pretrained(str(minilm_path()))
    batch = tok(TEXTS, padding="max_length", truncation=True, max_length=16, return_tensors="pt")
    np.testing.assert_array_equal(mask, batch["attention_mask"].numpy().astype(bool))
    model = BertModel.from_pretrained(str(minilm_path())).eval()
    with torch.no_grad():
        ref = model(**batch).last_hidden_state.numpy()
    assert feats.shape == (2, 16, 384) and feats.dtype == np.float32
    assert np.abs(feats[mask] - ref[mask]).max() / np.abs(ref[mask]).max() < 1e-4
    assert np.all(feats[~mask] == 0.0)


def test_minilm_metadata(minilm):
    assert minilm.name == "all-MiniLM-L6-v2" and minilm.pretrained and minilm.dim == 384
    assert len(minilm.weights_hash) == 64
    assert TextEncoder.from_config({"kind": "minilm", "batch_size": 2}).weights_hash == minilm.weights_hash


def test_tokenizer_json_pads_and_truncates():
    tok = load_text_tokenizer(minilm_path())
    assert isinstance(tok, JsonTokenizer)
    ids, mask = tok(["a", "one two three four five six seven eight nine ten"], max_length=6)
    assert ids.shape == (2, 6) and ids.dtype == np.int32
    assert mask[0].tolist() == [True, True, True, False, False, False]
    assert mask[1].all() and ids[1, 0] == 101 and ids[1, -1] == 102  # [CLS] ... [SEP] kept
    assert (ids[0, 3:] == tok.pad_id).all()


def test_sentencepiece_fallback(tmp_path):
    import sentencepiece

    corpus = tmp_path / "corpus.txt"
    corpus.write_text("\n".join(["walk to the sofa", "sit on the chair", "lie down on the bed", "step up the stairs"] * 20))
    sentencepiece.SentencePieceTrainer.Train(
        input=str(corpus), model_prefix=str(tmp_path / "spiece"), vocab_size=25, pad_id=0, eos_id=1, unk_id=2, bos_id=-1
    )
    tok = load_text_tokenizer(tmp_path)
    assert isinstance(tok, SentencePieceTokenizer)
    sp = sentencepiece.SentencePieceProcessor(model_file=str(tmp_path / "spiece.model"))
    short, long = "walk to the sofa", "lie down on the bed and then step up the stairs"
    expected = sp.EncodeAsIds(short) + [1]
    length = len(expected) + 2
    assert len(sp.EncodeAsIds(long)) + 1 > length
    ids, mask = tok([short, long], max_length=length)
    assert ids[0, : len(expected)].tolist() == expected and mask[0].sum() == len(expected)
    assert (ids[0, len(expected):] == 0).all()
    assert mask[1].all() and ids[1, -1] == 1  # truncated, </s> kept


def test_missing_tokenizer_is_clear(tmp_path):
    with pytest.raises(DataError, match="tokenizer.json or spiece.model"):
        load_text_tokenizer(tmp_path)
    (tmp_path / "tokenizer.json").write_text("{broken")
    with pytest.raises(DataError, match="tokenizer.json"):
        load_text_tokenizer(tmp_path)


def test_bad_requests(minilm):
    with pytest.raises(ScemosError, match="unknown text encoder"):
        load_text_encoder("gpt")
    with pytest.raises(ScemosError, match="checkpoint folder"):
        load_text_encoder("t5")
    with pytest.raises(ScemosError, match="list of strings"):
        minilm.encode("not a list", 8)
