"""Datasets on disk (docs/dataset_format.md): the writer, the lazy reader and the validator."""

from scemos_jax.dataset.reader import Dataset, Scene, Sequence, open_dataset
from scemos_jax.dataset.types import (
    ACTIONS, FORMAT_NAME, FORMAT_VERSION, SPLITS, Annotation, SceneMesh, SceneObject,
)
from scemos_jax.dataset.validate import Problem, validate_dataset
from scemos_jax.dataset.writer import DatasetWriter

__all__ = [
    "ACTIONS", "FORMAT_NAME", "FORMAT_VERSION", "SPLITS", "Annotation", "Dataset", "DatasetWriter",
    "Problem", "Scene", "SceneMesh", "SceneObject", "Sequence", "open_dataset", "validate_dataset",
]
