"""Per-feature normalisation statistics (HumanML3D recipe) and their .npz files.

mean: per feature over every frame of the training split; std: the per-feature std averaged
within each group of layout.GROUPS (so e.g. all 63 root-relative positions share one scale),
the four root channels' std divided by the root feature bias (HumanML3D's `feat_bias`: a root
error then weighs more in every normalised loss, since it accumulates along the trajectory), then
floored at MIN_STD so constant groups (contacts of a dataset without contacts) stay finite.
"""

from __future__ import annotations

import dataclasses
import os
import zipfile
from typing import Iterable

import jax
import numpy as np

from scemos_jax.errors import DataError
from scemos_jax.io_utils import atomic_save_npz
from scemos_jax.motion import layout

MIN_STD = 1e-6
ROOT_FEATURE_BIAS = 5.0  # HumanML3D's value; 1.0 gives the plain group stds
ROOT_CHANNELS = slice(layout.ROOT_YAW_VEL.start, layout.ROOT_HEIGHT.stop)  # yaw vel, planar vel, height


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class NormStats:
    """mean, std: (263,) float32 arrays (a pytree, so it can be passed into jitted functions)."""

    mean: object
    std: object

    def normalize(self, features):
        """(features - mean) / std, features (..., 263)."""
        return (features - self.mean) / self.std

    def denormalize(self, z):
        """z * std + mean, z (..., 263)."""
        return z * self.std + self.mean


def normalize(features, stats: NormStats):
    """(features - mean) / std. features: (..., 263)."""
    return stats.normalize(features)


def denormalize(z, stats: NormStats):
    """Inverse of `normalize`. z: (..., 263)."""
    return stats.denormalize(z)


def compute_stats(feature_arrays: Iterable[np.ndarray], root_bias: float = ROOT_FEATURE_BIAS) -> NormStats:
    """Statistics over every frame of `feature_arrays` (each (T_i, 263) or (..., T_i, 263)).

    root_bias (> 0): the std of the root channels (ROOT_CHANNELS) is divided by it.

    Means and variances are merged in float64 with Chan's parallel update (no catastrophic
    cancellation on long datasets).
    """
    count, mean, m2 = 0, np.zeros(layout.FEATURE_DIM), np.zeros(layout.FEATURE_DIM)
    for i, arr in enumerate(feature_arrays):
        a = np.asarray(arr, dtype=np.float64)
        if a.ndim < 2 or a.shape[-1] != layout.FEATURE_DIM:
            raise ValueError(f"compute_stats: array {i} has shape {a.shape}, expected (..., T, {layout.FEATURE_DIM})")
        a = a.reshape(-1, layout.FEATURE_DIM)
        if not np.isfinite(a).all():
            raise ValueError(f"compute_stats: array {i} has non-finite values")
        n = len(a)
        if n == 0:
            continue
        a_mean = a.mean(axis=0)
        a_m2 = ((a - a_mean) ** 2).sum(axis=0)
        delta = a_mean - mean
        total = count + n
        mean = mean + delta * (n / total)
        m2 = m2 + a_m2 + delta**2 * (count * n / total)
        count = total
    if count == 0:
        raise ValueError("compute_stats: no frames")
    if not root_bias > 0:
        raise ValueError(f"compute_stats: root_bias must be > 0, got {root_bias}")
    std = np.sqrt(m2 / count)
    for group in layout.GROUPS.values():
        std[group] = std[group].mean()
    std[ROOT_CHANNELS] /= float(root_bias)
    std = np.maximum(std, MIN_STD)
    return NormStats(mean=mean.astype(np.float32), std=std.astype(np.float32))


def save_stats(path, stats: NormStats) -> None:
    """Write stats to `path` (.npz with mean, std, layout_version) atomically."""
    atomic_save_npz(path, {"mean": np.asarray(stats.mean, np.float32), "std": np.asarray(stats.std, np.float32),
                           "layout_version": np.int64(layout.FEATURE_LAYOUT_VERSION)})


def load_stats(path) -> NormStats:
    """Read stats written by `save_stats`; DataError naming the file if it is missing or malformed."""
    path = os.fspath(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise DataError(f"{path}: normalisation statistics not found") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:  # a truncated or foreign file
        raise DataError(f"{path}: not a readable .npz of normalisation statistics ({e})") from None
    missing = {"mean", "std", "layout_version"} - set(arrays)
    if missing:
        raise DataError(f"{path}: normalisation statistics lack {', '.join(sorted(missing))}")
    version = int(arrays["layout_version"])
    if version != layout.FEATURE_LAYOUT_VERSION:
        raise DataError(f"{path}: statistics are for feature layout v{version}, this code uses "
                        f"v{layout.FEATURE_LAYOUT_VERSION}; recompute them")
    mean, std = arrays["mean"], arrays["std"]
    for name, a in (("mean", mean), ("std", std)):
        if a.shape != (layout.FEATURE_DIM,):
            raise DataError(f"{path}: {name} has shape {a.shape}, expected ({layout.FEATURE_DIM},)")
        if not np.isfinite(a).all():
            raise DataError(f"{path}: {name} has non-finite values")
    if (std <= 0).any():
        raise DataError(f"{path}: std has non-positive entries")
    return NormStats(mean=mean.astype(np.float32), std=std.astype(np.float32))
