"""Read Hugging Face checkpoint folders and map their tensors onto Flax parameter trees.

A folder holds `config.json` and either `model.safetensors` or a sharded
`model.safetensors.index.json` (whose `weight_map` names the shard of every key). Each encoder gives
a table of `Rule`s: a regular expression over checkpoint keys, a Flax path template filled from the
expression's groups, and a transform. Every mismatch (missing, unexpected, wrong shape) is
collected before one `DataError` lists them all.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Mapping

import numpy as np
from flax import traverse_util

from scemos_jax.errors import DataError

SINGLE_FILE = "model.safetensors"
INDEX_FILE = "model.safetensors.index.json"


def _linear(w: np.ndarray) -> np.ndarray:
    """torch Linear (out, in) -> Flax Dense kernel (in, out)."""
    return w.T


def _conv(w: np.ndarray) -> np.ndarray:
    """torch Conv2d OIHW -> Flax Conv HWIO."""
    return w.transpose(2, 3, 1, 0)


def _identity(w: np.ndarray) -> np.ndarray:
    return w


TRANSFORMS: dict[str, Callable[[np.ndarray], np.ndarray]] = {"linear": _linear, "conv": _conv, "none": _identity}


@dataclass(frozen=True)
class Rule:
    """Checkpoint key pattern (full match) -> Flax path template ('a/{0}/kernel') and transform name."""

    pattern: str
    target: str
    transform: str = "none"


def checkpoint_dir(path: str | Path) -> Path:
    """The folder as a Path, or a DataError naming what is missing."""
    folder = Path(path).expanduser()
    if not folder.is_dir():
        raise DataError(f"{folder}: checkpoint folder does not exist")
    if not (folder / "config.json").is_file():
        raise DataError(f"{folder / 'config.json'}: missing (a Hugging Face checkpoint folder needs config.json)")
    if not (folder / SINGLE_FILE).is_file() and not (folder / INDEX_FILE).is_file():
        raise DataError(f"{folder}: neither {SINGLE_FILE} nor {INDEX_FILE} exists")
    return folder


def read_config(path: str | Path) -> dict:
    """The parsed config.json of a checkpoint folder."""
    file = checkpoint_dir(path) / "config.json"
    try:
        config = json.loads(file.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise DataError(f"{file}: cannot parse JSON ({err})") from err
    if not isinstance(config, dict):
        raise DataError(f"{file}: expected a JSON object")
    return config


def weight_files(path: str | Path) -> list[Path]:
    """The safetensors files of a folder (one, or every shard the index names), sorted."""
    folder = checkpoint_dir(path)
    if (folder / SINGLE_FILE).is_file():
        return [folder / SINGLE_FILE]
    index = folder / INDEX_FILE
    try:
        weight_map = json.loads(index.read_text())["weight_map"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as err:
        raise DataError(f"{index}: not a safetensors index with a weight_map ({err})") from err
    shards = sorted({folder / name for name in weight_map.values()})
    for shard in shards:
        if not shard.is_file():
            raise DataError(f"{shard}: shard named by {index.name} is missing")
    return shards


def weights_hash(path: str | Path) -> str:
    """sha256 over the weight files' bytes (in sorted order), for cache keys."""
    digest = hashlib.sha256()
    for file in weight_files(path):
        with open(file, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 22), b""):
                digest.update(block)
    return digest.hexdigest()


class TensorReader:
    """Lazy access to every tensor of a folder: `keys()` and `get(key) -> float32 numpy`."""

    def __init__(self, path: str | Path):
        from safetensors import safe_open

        self._where: dict[str, Path] = {}
        self._handles = {}
        for file in weight_files(path):
            try:
                handle = safe_open(str(file), framework="np")
            except Exception as err:  # safetensors raises its own error types
                raise DataError(f"{file}: cannot read safetensors ({err})") from err
            self._handles[file] = handle
            for key in handle.keys():
                self._where[key] = file

    def keys(self) -> list[str]:
        return sorted(self._where)

    def shape(self, key: str) -> tuple[int, ...]:
        return tuple(self._handles[self._where[key]].get_slice(key).get_shape())

    def get(self, key: str) -> np.ndarray:
        handle = self._handles[self._where[key]]
        if handle.get_slice(key).get_dtype() == "BF16":
            return self._bf16(key)
        return np.asarray(handle.get_tensor(key), dtype=np.float32)

    def _bf16(self, key: str) -> np.ndarray:
        # numpy has no bfloat16; ml_dtypes (a JAX dependency) reads the raw bits
        import ml_dtypes
        from safetensors import safe_open

        with safe_open(str(self._where[key]), framework="flax") as handle:
            return np.asarray(handle.get_tensor(key).astype(ml_dtypes.bfloat16), dtype=np.float32)


def _flatten(tree: Mapping, prefix: str = "") -> dict[str, tuple[int, ...]]:
    """Nested dict of arrays/ShapeDtypeStructs -> {'a/b/kernel': shape}."""
    flat = {}
    for name, value in tree.items():
        key = f"{prefix}{name}"
        if isinstance(value, Mapping):
            flat.update(_flatten(value, key + "/"))
        else:
            flat[key] = tuple(value.shape)
    return flat


def map_checkpoint(
    source: str | Path,
    reader: TensorReader,
    rules: Iterable[Rule],
    expected: Mapping,
    ignore: Iterable[str] = (),
    strip_prefixes: Iterable[str] = (),
) -> dict:
    """Build the Flax params tree `expected` (shapes, e.g. from `jax.eval_shape`) from checkpoint tensors.

    Keys matching an `ignore` pattern are skipped unread; `strip_prefixes` (e.g. 'bert.') are
    removed first so task checkpoints load too. Raises one DataError listing every mismatch.
    """
    compiled = [(re.compile(rule.pattern), rule) for rule in rules]
    ignored = [re.compile(pattern) for pattern in ignore]
    want = _flatten(expected)
    have: dict[str, np.ndarray] = {}
    problems: list[str] = []
    for key in reader.keys():
        name = key
        for prefix in strip_prefixes:
            if name.startswith(prefix):
                name = name[len(prefix):]
                break
        if any(pattern.fullmatch(name) for pattern in ignored):
            continue
        for pattern, rule in compiled:
            match = pattern.fullmatch(name)
            if match:
                break
        else:
            problems.append(f"unexpected key {key} {list(reader.shape(key))}")
            continue
        target = rule.target.format(*match.groups())
        if target in have:
            continue  # an alias (e.g. T5's encoder.embed_tokens beside shared) already filled it
        if target not in want:
            problems.append(f"unexpected key {key} {list(reader.shape(key))} (maps to {target}, which the model lacks)")
            continue
        value = TRANSFORMS[rule.transform](reader.get(key))
        if tuple(value.shape) != want[target]:
            problems.append(
                f"wrong shape for {key}: checkpoint {list(reader.shape(key))} -> {list(value.shape)}, "
                f"model {target} expects {list(want[target])}"
            )
            continue
        have[target] = np.ascontiguousarray(value, dtype=np.float32)
    for target in sorted(set(want) - set(have)):
        if not any(f"{target} expects" in p or f"maps to {target}," in p for p in problems):
            problems.append(f"missing parameter {target} {list(want[target])}")
    if problems:
        listing = "\n  ".join(problems)
        raise DataError(f"{source}: checkpoint does not fit the model ({len(problems)} problems):\n  {listing}")
    return traverse_util.unflatten_dict(dict(have), sep="/")


def config_value(config: Mapping, key: str, default=None, *, source: str | Path = "config.json"):
    """config[key], or `default`; a DataError naming the file when there is no default."""
    if key in config and config[key] is not None:
        return config[key]
    if default is None:
        raise DataError(f"{source}: config.json lacks required field {key!r}")
    return default
