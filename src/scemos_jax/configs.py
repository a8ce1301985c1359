"""Experiment configs: load `experiments/FILE.py[:variant]` (or a shipped one by name, `tokenizer:tiny`),
apply overrides in ml_collections' config-flag syntax (`--config.a.b=value`, `--config.a.b value`,
`--config.flag`, `--noconfig.flag`; the command line turns them into `a.b=value` strings), save.

A config file is a Python module with `get_config(arg=None) -> ml_collections.ConfigDict`. Overrides
are parsed to the type of the field they replace, so `--config.optimizer.lr=1e-4` stays a float and
`--config.model.causal=false` becomes a bool; an unknown key is an error that names it. Values that
cannot run (a batch size of 0, total_steps <= 0, a negative keep_checkpoints) are refused by
`validate_config` when the config is loaded, before any command does work.

Every config read (a config file, a workdir's config.json, an exported model's) passes through
`config_from_dict`, which spells a renamed task (RENAMED_TASKS) today's way, so workdirs and weights
made before the rename keep loading; the old shipped config names are refused with the new one.
"""

from __future__ import annotations

import ast
import importlib.util
import json
import math
import os
import pathlib
import sys
from typing import Any, Iterable

import ml_collections

from scemos_jax.errors import ScemosError
# Re-exported: evaluate/, pipeline/ and train/ import it from here.
from scemos_jax.io_utils import atomic_write_text  # noqa: F401

CONFIG_FILENAME = "config.json"
# Old `config.task` -> today's; each shipped config file is named after its task, so also old file names.
RENAMED_TASKS = {"vqvae": "tokenizer"}

_TRUE = {"true", "1", "yes", "on"}
_FALSE = {"false", "0", "no", "off"}


def _split_spec(spec: str) -> tuple[str, str | None]:
    # A Windows drive letter never occurs here; the last ':' after '.py' or after a bare name
    # ("tokenizer:tiny") separates the variant.
    path, sep, variant = spec.rpartition(":")
    if not sep or not (path.endswith(".py") or _is_bare_name(path)):
        path, variant = spec, None
    return path, (variant or None)


def _is_bare_name(name: str) -> bool:
    return bool(name) and "/" not in name and "\\" not in name and "." not in name


def shipped_configs_dir() -> pathlib.Path:
    """The folder of the experiment configs installed with the package (the top-level experiments/)."""
    from scemos_jax import experiments

    return pathlib.Path(experiments.__file__).parent


def config_path(name: str) -> pathlib.Path:
    """The config file `name` means: an existing file as given; else a shipped config named
    `tokenizer`, `tokenizer.py` or `experiments/tokenizer.py` (so the README's commands work from any folder)."""
    path = pathlib.Path(name)
    if path.is_file():
        return path
    stem = name[:-3] if name.endswith(".py") else name
    if _is_bare_name(stem) or (path.suffix == ".py" and path.parent.name == "experiments"):
        shipped = shipped_configs_dir() / f"{pathlib.Path(stem).name}.py"
        if shipped.is_file():
            return shipped
        renamed = RENAMED_TASKS.get(pathlib.Path(stem).name)
        if renamed:
            raise ScemosError(f"config {name} was renamed: use {path.with_name(renamed + path.suffix)} "
                              "(the same variants)")
    names = sorted(p.stem for p in shipped_configs_dir().glob("*.py") if p.stem not in ("__init__", "common"))
    raise ScemosError(f"config file not found: {name} (shipped configs: {', '.join(names)}; "
                      "name one as e.g. tokenizer:tiny)")


def _import_config_module(path: pathlib.Path):
    folder = str(path.resolve().parent)
    # Config files import their siblings (`common.py`); drop stale copies from other folders.
    saved_path, saved_common = list(sys.path), sys.modules.pop("common", None)
    sys.path.insert(0, folder)
    try:
        spec = importlib.util.spec_from_file_location(f"scemos_config_{path.stem}", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    except ScemosError:
        raise
    except Exception as exc:  # a broken config file is the user's input problem
        raise ScemosError(f"cannot import config {path}: {type(exc).__name__}: {exc}") from exc
    finally:
        sys.path[:] = saved_path
        sys.modules.pop("common", None)
        if saved_common is not None:
            sys.modules["common"] = saved_common
    if not hasattr(module, "get_config"):
        raise ScemosError(f"config {path} defines no get_config(arg=None)")
    return module


def load_config(spec: str, overrides: Iterable[str] = ()) -> ml_collections.ConfigDict:
    """Build the config named by `spec` ("experiments/tokenizer.py:tiny") and apply `overrides`."""
    name, variant = _split_spec(spec)
    path = config_path(name)
    module = _import_config_module(path)
    try:
        config = module.get_config(variant)
    except ScemosError:
        raise
    except (KeyError, ValueError) as exc:
        raise ScemosError(f"config {path}: variant {variant!r}: {exc}") from exc
    if not isinstance(config, ml_collections.ConfigDict):
        raise ScemosError(f"config {path}: get_config must return an ml_collections.ConfigDict")
    config = config_from_dict(config.to_dict())
    apply_overrides(config, overrides)
    return config


# Value rules by leaf name, at any depth (a pipeline config nests model configs: `planner.batch_size`).
_POSITIVE_INTS = ("total_steps", "batch_size", "batch", "window", "window_stride", "tokens_per_window",
                  "frames_per_token", "sequence_tokens", "log_every", "checkpoint_every", "bev_stride",
                  "bev_capture_stride", "bev_spp", "bev_size", "grid", "text_len", "max_cases", "max_frames",
                  "min_frames", "keep_checkpoints", "eval_batches")  # keep_checkpoints 0 would delete the trained model
_NON_NEGATIVE_INTS = ("num_workers", "prefetch", "warmup_steps", "bev_every", "eval_every")
_POSITIVE_NUMBERS = ("fps", "lr", "radius", "ceiling_cut")


def validate_config(config: ml_collections.ConfigDict, prefix: str = "config") -> None:
    """Raise ScemosError naming the first field whose value cannot run (a batch size of 0, a negative
    keep_checkpoints, total_steps <= 0, ...), before any work or any write to a workdir."""
    for key, value in config.items():
        where = f"{prefix}.{key}"
        if isinstance(value, ml_collections.ConfigDict):
            validate_config(value, where)
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            continue  # "" or None: the code's default applies
        if key in _POSITIVE_INTS and not (float(value).is_integer() and value >= 1):
            raise ScemosError(f"{where} = {value!r}: must be a positive integer")
        if key in _NON_NEGATIVE_INTS and not (float(value).is_integer() and value >= 0):
            raise ScemosError(f"{where} = {value!r}: must be an integer >= 0")
        if key in _POSITIVE_NUMBERS and not (math.isfinite(value) and value > 0):
            raise ScemosError(f"{where} = {value!r}: must be a positive number")


def _parse_value(text: str, current: Any, key: str) -> Any:
    if isinstance(current, bool):
        low = text.strip().lower()
        if low in _TRUE:
            return True
        if low in _FALSE:
            return False
        raise ScemosError(f"--config.{key}: expected a bool (true/false), got {text!r}")
    if isinstance(current, int):
        try:
            return int(text)
        except ValueError:
            try:
                as_float = float(text)
            except ValueError:
                as_float = None
            if as_float is not None and as_float.is_integer():
                return int(as_float)  # "1e5" for a step count
            raise ScemosError(f"--config.{key}: expected an int, got {text!r}") from None
    if isinstance(current, float):
        try:
            return float(text)
        except ValueError:
            raise ScemosError(f"--config.{key}: expected a float, got {text!r}") from None
    if isinstance(current, (tuple, list)):
        try:
            value = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            raise ScemosError(f"--config.{key}: expected a tuple/list literal, got {text!r}") from None
        if not isinstance(value, (tuple, list)):
            value = (value,)
        return type(current)(value)
    if current is None:
        # A field that is None by default takes a Python literal where one parses, else the string.
        try:
            return ast.literal_eval(text)
        except (ValueError, SyntaxError):
            return text
    if isinstance(current, str):
        return text
    raise ScemosError(f"--config.{key}: cannot override a field of type {type(current).__name__}")


def apply_overrides(config: ml_collections.ConfigDict, overrides: Iterable[str]) -> None:
    """Apply `--config.a.b=value` (or `a.b=value`) strings in place; unknown keys raise ScemosError.

    Every loaded config passes here (with or without overrides), so this is where `validate_config`
    checks the values."""
    for raw in overrides:
        item = raw[len("--config."):] if raw.startswith("--config.") else raw
        key, sep, text = item.partition("=")
        if not key:
            raise ScemosError(f"bad override {raw!r}: expected --config.KEY=VALUE")
        parts = key.split(".")
        node = config
        for i, part in enumerate(parts[:-1]):
            if not isinstance(node, ml_collections.ConfigDict) or part not in node:
                raise ScemosError(f"unknown config key {'.'.join(parts[:i + 1])!r} (in --config.{key})")
            node = node[part]
        leaf = parts[-1]
        if not isinstance(node, ml_collections.ConfigDict) or leaf not in node:
            raise ScemosError(f"unknown config key {key!r}")
        if isinstance(node[leaf], ml_collections.ConfigDict):
            raise ScemosError(f"--config.{key} names a group, not a value")
        if not sep:  # a bare --config.FLAG sets a bool true, as ml_collections' config flags do
            if not isinstance(node[leaf], bool):
                raise ScemosError(f"--config.{key} needs a value (--config.{key}=VALUE): it is not a bool")
            text = "true"
        value = _parse_value(text, node[leaf], key)
        with node.unlocked():
            node[leaf] = value
    validate_config(config)


def flatten(config: ml_collections.ConfigDict, prefix: str = "") -> dict[str, Any]:
    """{"a.b.c": value} of every leaf, in the config's order (what `--config.a.b.c` overrides)."""
    out: dict[str, Any] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, ml_collections.ConfigDict):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


# Keys whose default means "nothing changes" (fine-tuning, train/finetune.py): left out of a config's
# JSON while at that default, so configs saved and stage hashes taken before they existed stay equal.
UNSET_WHEN_EMPTY = ("init_from", "train_only")


def _without_unset(tree):
    if not isinstance(tree, dict):
        return tree
    return {k: _without_unset(v) for k, v in tree.items() if not (k in UNSET_WHEN_EMPTY and v == "")}


def config_to_json(config: ml_collections.ConfigDict) -> str:
    """A stable JSON text of the config (sorted keys; tuples become lists; UNSET_WHEN_EMPTY keys
    left out while empty)."""
    return json.dumps(_without_unset(config.to_dict()), indent=2, sort_keys=True, default=str)


def save_config(config: ml_collections.ConfigDict, workdir: os.PathLike) -> pathlib.Path:
    """Write the resolved config to WORKDIR/config.json (atomically) and return the path."""
    path = pathlib.Path(workdir) / CONFIG_FILENAME
    atomic_write_text(path, config_to_json(config) + "\n")
    return path


def config_from_workdir(workdir: os.PathLike) -> ml_collections.ConfigDict:
    """The config a workdir was trained with (WORKDIR/config.json)."""
    path = pathlib.Path(workdir) / CONFIG_FILENAME
    if not path.is_file():
        raise ScemosError(f"{workdir} has no {CONFIG_FILENAME}: not a training workdir")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise ScemosError(f"{path}: not valid JSON ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict):
        raise ScemosError(f"{path}: must be a JSON object")
    return config_from_dict(data)


# Keys of a pipeline config's generate / evaluate blocks added after configs were saved (a shipped
# release carries one), with the value that behaves as those configs did: filled in when read, so
# that `--config.generate.candidates=4` applies to an old config too.
ADDED_PIPELINE_KEYS = {("generate", "candidates"): 1, ("evaluate", "one_candidate"): True}


def config_from_dict(data: dict) -> ml_collections.ConfigDict:
    """A ConfigDict of a config read from a file, every `task` at any depth (a pipeline config nests
    model configs) named as today (RENAMED_TASKS: a tokenizer saved as "vqvae" reads as "tokenizer"),
    and the ADDED_PIPELINE_KEYS its generate / evaluate blocks lack at their old values."""
    def current(value):
        if not isinstance(value, dict):
            return value
        return {k: RENAMED_TASKS.get(v, v) if k == "task" and isinstance(v, str) else current(v)
                for k, v in value.items()}

    out = current(data)
    for (block, key), old in ADDED_PIPELINE_KEYS.items():
        if isinstance(out.get(block), dict):
            out[block].setdefault(key, old)
    return ml_collections.ConfigDict(out)


def config_differences(a: ml_collections.ConfigDict, b: ml_collections.ConfigDict) -> list[str]:
    """Dotted keys whose values differ between two configs (JSON-normalised, so tuples equal lists)."""
    da, db = json.loads(config_to_json(a)), json.loads(config_to_json(b))
    out: list[str] = []

    def walk(x, y, prefix):
        if isinstance(x, dict) and isinstance(y, dict):
            for k in sorted(set(x) | set(y)):
                walk(x.get(k, "<missing>"), y.get(k, "<missing>"), f"{prefix}{k}.")
        elif x != y:
            out.append(prefix[:-1])

    walk(da, db, "")
    return out
