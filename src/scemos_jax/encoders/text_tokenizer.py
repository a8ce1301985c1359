"""Text tokenizers (text to word-piece ids; not the motion tokenizer of models/tokenizer.py) for the
text encoders: `tokenizer.json` via the `tokenizers` library, or a sentencepiece `spiece.model`
(the T5 fallback).

`text_tokenizer(texts, max_length) -> (ids int32 (B, max_length), mask bool (B, max_length))`: every
batch is padded to exactly `max_length` (fixed shapes under jit) and truncated to it, keeping the
special tokens the checkpoint's post-processor adds ([CLS] ... [SEP] for BERT, ... </s> for T5).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from scemos_jax.errors import DataError, ScemosError

PAD_CANDIDATES = ("[PAD]", "<pad>", "<|pad|>")


def _check_batch(texts, max_length: int) -> list[str]:
    if isinstance(texts, str) or not all(isinstance(t, str) for t in texts):
        raise ScemosError("text tokenizer input must be a list of strings")
    if max_length < 2:
        raise ScemosError(f"max_length must be at least 2, got {max_length}")
    return list(texts)


def _pad_token(folder: Path) -> str | None:
    """The pad token named by tokenizer_config.json or special_tokens_map.json, if any."""
    for name in ("tokenizer_config.json", "special_tokens_map.json"):
        file = folder / name
        if file.is_file():
            try:
                token = json.loads(file.read_text()).get("pad_token")
            except (OSError, json.JSONDecodeError) as err:
                raise DataError(f"{file}: cannot parse JSON ({err})") from err
            if isinstance(token, dict):
                token = token.get("content")
            if isinstance(token, str):
                return token
    return None


class JsonTokenizer:
    """A `tokenizers` tokenizer from tokenizer.json, padded/truncated to a fixed length."""

    def __init__(self, file: Path):
        from tokenizers import Tokenizer

        try:
            self._tok = Tokenizer.from_file(str(file))
        except Exception as err:  # tokenizers raises a bare Exception on bad files
            raise DataError(f"{file}: cannot load the text tokenizer ({err})") from err
        self.file = file
        pad = _pad_token(file.parent)
        candidates = ([pad] if pad else []) + list(PAD_CANDIDATES)
        self.pad_id = next((self._tok.token_to_id(t) for t in candidates if self._tok.token_to_id(t) is not None), None)
        if self.pad_id is None:
            raise DataError(f"{file}: text tokenizer has no padding token (looked for {', '.join(candidates)})")

    def __call__(self, texts, max_length: int) -> tuple[np.ndarray, np.ndarray]:
        texts = _check_batch(texts, max_length)
        self._tok.enable_truncation(max_length)
        self._tok.enable_padding(length=max_length, pad_id=self.pad_id)
        encodings = self._tok.encode_batch(texts)
        ids = np.asarray([e.ids for e in encodings], np.int32).reshape(len(texts), max_length)
        mask = np.asarray([e.attention_mask for e in encodings], bool).reshape(len(texts), max_length)
        return ids, mask


class SentencePieceTokenizer:
    """T5's spiece.model: pieces, then </s>; truncation keeps the </s> as transformers' T5Tokenizer does."""

    def __init__(self, file: Path):
        import sentencepiece

        self._sp = sentencepiece.SentencePieceProcessor()
        try:
            self._sp.Load(str(file))
        except Exception as err:  # sentencepiece raises OSError or RuntimeError
            raise DataError(f"{file}: cannot load sentencepiece model ({err})") from err
        self.file = file
        self.pad_id = max(self._sp.pad_id(), 0)
        self.eos_id = self._sp.eos_id()

    def __call__(self, texts, max_length: int) -> tuple[np.ndarray, np.ndarray]:
        texts = _check_batch(texts, max_length)
        ids = np.full((len(texts), max_length), self.pad_id, np.int32)
        mask = np.zeros((len(texts), max_length), bool)
        for row, pieces in enumerate(self._sp.EncodeAsIds(texts)):
            tokens = list(pieces)[: max_length - 1] + ([self.eos_id] if self.eos_id >= 0 else [])
            ids[row, : len(tokens)] = tokens
            mask[row, : len(tokens)] = True
        return ids, mask


def load_text_tokenizer(path: str | Path):
    """The text tokenizer of a checkpoint folder: tokenizer.json first, spiece.model as the fallback."""
    folder = Path(path).expanduser()
    if (folder / "tokenizer.json").is_file():
        return JsonTokenizer(folder / "tokenizer.json")
    if (folder / "spiece.model").is_file():
        return SentencePieceTokenizer(folder / "spiece.model")
    raise DataError(f"{folder}: no text tokenizer found (need tokenizer.json or spiece.model)")
