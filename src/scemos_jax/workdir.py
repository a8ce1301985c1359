"""The pipeline workdir's layout (docs/pipeline_stages.md): every path the stages write and
generation and evaluation read is named here, and only here.

    W/config.json            the resolved pipeline config
    W/stats.npz              normalisation statistics of the training split (generation reads it)
    W/tokenizer/ planner/ refiner/ evaluator/    `scemos train` workdirs
    W/tokenizer/tokens/<checkpoint id>/          `scemos tokenize` output
    W/baselines/a1/{tokenizer,planner,refiner}/, W/baselines/a1/stats.npz   the A1 baseline
    W/manifest.json          the evaluation manifest (versioned, content-hashed)
    W/report.json, W/report.md
    W/stages/<stage>.json    stage markers: {"stage", "hash", "seconds", "outputs"}
"""

from __future__ import annotations

import pathlib

STATS = "stats.npz"
TOKENIZER, PLANNER, REFINER, EVALUATOR = "tokenizer", "planner", "refiner", "evaluator"
# The model folders; each is named after the `config.task` it was trained with.
MODELS = (TOKENIZER, PLANNER, REFINER, EVALUATOR)
BASELINES = "baselines"
A1 = "a1"
MANIFEST = "manifest.json"
REPORT_JSON, REPORT_MD = "report.json", "report.md"
STAGES = "stages"
CONFIG = "config.json"
# Everything the pipeline writes at W's top level: a folder without W/config.json that holds any
# of these is not a pipeline workdir scemos made, and is refused rather than overwritten.
OUTPUTS = (CONFIG, STATS, TOKENIZER, PLANNER, REFINER, EVALUATOR, BASELINES, MANIFEST, REPORT_JSON, REPORT_MD, STAGES)


def model_dir(workdir, name: str) -> pathlib.Path:
    return pathlib.Path(workdir) / name


def baseline_dir(workdir, name: str = A1) -> pathlib.Path:
    """A baseline's own pipeline-shaped folder (tokenizer/, planner/, refiner/, stats.npz)."""
    return pathlib.Path(workdir) / BASELINES / name


def marker_path(workdir, stage: str) -> pathlib.Path:
    return pathlib.Path(workdir) / STAGES / f"{stage}.json"
