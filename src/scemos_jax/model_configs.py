"""The single-model configs of one pipeline run, derived from the pipeline config's blocks.

The top-level `data` keys (root, cache_dir, fps, num_workers) and the whole `encoders` block are
copied into each model block, and the planner and refiner are pointed at their tokenizer's
workdir, so every model reads the same dataset, cache and encoders. The top-level `checkpoint`
("latest" | "best") picks which checkpoint of each model the later stages read.
"""

from __future__ import annotations

import pathlib

import ml_collections

from scemos_jax import workdir as layout
from scemos_jax.errors import ScemosError

SHARED_DATA_KEYS = ("root", "cache_dir", "fps", "num_workers")
MODEL_BLOCKS = layout.MODELS  # each block named after its config.task
# Read with their best checkpoint under checkpoint = "best" (the evaluator, the metric's yardstick,
# always with its newest, so reports of either choice share one scale).
BEST_READ = ("tokenizer", "planner", "refiner")


def checkpoint_choice(config: ml_collections.ConfigDict) -> str:
    """config.checkpoint: "latest" (each model's newest checkpoint; also when absent, as in workdirs
    made before the key) or "best" (the lowest validation loss, kept when trained with eval_every > 0)."""
    from scemos_jax.train.checkpoint import WHICH

    which = str(config.get("checkpoint", "latest"))
    if which not in WHICH:
        raise ScemosError(f"config.checkpoint must be one of {', '.join(WHICH)}, got {which!r}")
    return which


def _with_shared(config: ml_collections.ConfigDict, block: ml_collections.ConfigDict) -> ml_collections.ConfigDict:
    out = ml_collections.ConfigDict(block.to_dict())
    with out.unlocked():
        for key in SHARED_DATA_KEYS:
            if key in config.data:
                out.data[key] = config.data[key]
        for key, value in config.encoders.items():
            out.encoders[key] = value
        out.seed = int(config.seed)
    return out


def check_pipeline_config(config: ml_collections.ConfigDict) -> None:
    """Clear errors for a pipeline config that cannot run (missing root, codebook mismatch, ...)."""
    for name in ("data", "encoders", "tokenizer", "planner", "refiner", "evaluator", "evaluate"):
        if name not in config:
            raise ScemosError(f"pipeline config lacks the {name!r} block (use experiments/scemos.py)")
    if not str(config.data.get("root", "")):
        raise ScemosError("config.data.root is not set; pass --config.data.root=DATA")
    for name in MODEL_BLOCKS:
        if config[name].get("task") != name:
            raise ScemosError(f"config.{name}.task must be {name!r}, got {config[name].get('task')!r}")
    k_vq, k_pl = int(config.tokenizer.model.codebook_size), int(config.planner.model.codebook_size)
    if k_vq != k_pl:
        raise ScemosError(f"config.planner.model.codebook_size={k_pl} differs from the tokenizer's {k_vq}")
    _check_checkpoint_choice(config)


def _check_checkpoint_choice(config: ml_collections.ConfigDict) -> None:
    """One choice for the whole run, and under "best" every model read that way validates."""
    which = checkpoint_choice(config)
    for name in ("planner", "refiner"):  # a block's own choice would miss the tokens tokenize wrote
        own = str(config[name].get("tokenizer_checkpoint", "latest"))
        if own not in ("latest", which):
            raise ScemosError(f"config.{name}.tokenizer_checkpoint={own!r} differs from config.checkpoint={which!r}; "
                              f"in a pipeline set --config.checkpoint={own} instead")
    if which != "best":
        return
    read = {name: config[name] for name in BEST_READ}
    if config.get("baselines", {}).get("a1", False):
        read["baselines.a1_tokenizer"] = config.baselines.a1_tokenizer
    for name, block in read.items():
        if not int(block.get("eval_every", 0) or 0):
            raise ScemosError(f"config.checkpoint='best' reads the best checkpoint by validation loss, but "
                              f"config.{name}.eval_every=0 keeps none; set --config.{name}.eval_every=N")


def model_config(config: ml_collections.ConfigDict, name: str, workdir, tokenizer_block: str = "tokenizer",
                 tokenizer_dir: pathlib.Path | None = None) -> ml_collections.ConfigDict:
    """The config `scemos train` gets for model `name` of this pipeline (data/encoders shared)."""
    block = config[name] if name in config else config.baselines[name]
    out = _with_shared(config, block)
    if out.task in ("planner", "refiner"):
        tok_dir = tokenizer_dir or layout.model_dir(workdir, layout.TOKENIZER)
        which = checkpoint_choice(config)
        with out.unlocked():
            out.tokenizer_workdir = str(pathlib.Path(tok_dir).resolve())
            if which != "latest":  # set only then: "latest" keeps the payloads (stage hashes) of earlier runs
                out.tokenizer_checkpoint = which
            if out.task == "planner":
                out.model.codebook_size = int(config[tokenizer_block].model.codebook_size
                                              if tokenizer_block in config
                                              else config.baselines[tokenizer_block].model.codebook_size)
    return out
