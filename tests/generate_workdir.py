"""A tiny pipeline workdir (tokenizer, planner, refiner, stats) with random-weight models, written
through the real training-checkpoint code, for the generation tests. Not a test module."""

from __future__ import annotations

import hashlib
import pathlib

import jax
import numpy as np

from scemos_jax.bench._random_batches import random_batch, random_data
from scemos_jax.bench._random_models import random_variables
from scemos_jax.configs import config_to_json, load_config, save_config
from scemos_jax.motion import compute_stats, features_from_joints, save_stats
from scemos_jax.train.checkpoint import BEST_FOLDER, Checkpointer
from scemos_jax.train.optim import make_optimizer
from scemos_jax.train.state import create_state
from scemos_jax.train.tasks import get_task

ROOT = pathlib.Path(__file__).resolve().parents[1]
TEXT_DIM = 384  # MiniLM's width: the CLI's text encoder


GOAL_PLANNER = ("--config.model.goal_input=true", "--config.model.loss.goal_weight=1.0")  # goal input + head


def tiny_configs(data_root: str = "", planner_overrides=()):
    """Tiny configs of the three models, agreeing on the codebook and the text width."""
    common = [f"--config.data.root={data_root}"] if data_root else []
    vq = load_config(str(ROOT / "experiments/tokenizer.py:tiny"), common)
    pl = load_config(str(ROOT / "experiments/planner.py:tiny"),
                     common + [f"--config.encoders.text_dim={TEXT_DIM}", *planner_overrides])
    rf = load_config(str(ROOT / "experiments/refiner.py:tiny"), common)
    assert int(pl.model.codebook_size) == int(vq.model.codebook_size)
    return {"tokenizer": vq, "planner": pl, "refiner": rf}


def write_train_workdir(config, workdir: pathlib.Path, seed: int, steps=(0,), best: int | None = None) -> list:
    """config.json + a checkpoint of random variables at each of `steps` (the parameters shifted by
    the step, so each differs), as `scemos train` lays them out; `best`, one of `steps`, is also kept
    in checkpoints_best/ as a validating run keeps its best. Returns the saved states."""
    task = get_task(config, data=random_data({}, seed))
    batch = random_batch(task.batch_spec, 2, np.random.default_rng(seed))
    abstract = jax.eval_shape(task.init_variables, jax.random.PRNGKey(seed), batch)
    variables = random_variables(abstract, seed)
    state = create_state(variables, make_optimizer(config.optimizer, int(config.total_steps)), seed)
    workdir.mkdir(parents=True, exist_ok=True)
    save_config(config, workdir)
    ckpt = Checkpointer(workdir, max(2, len(steps)))
    saved = []
    for step in steps:
        params = jax.tree.map(lambda p: p + step, state.params) if step else state.params
        saved.append(state.replace(step=np.int32(step), params=params))
        ckpt.save(saved[-1], task.make_data(config, 2, 0, 1), config_to_json(config))
    ckpt.close()
    if best is not None:
        ckpt = Checkpointer(workdir, 1, folder=BEST_FOLDER)
        ckpt.save(saved[list(steps).index(best)], task.make_data(config, 2, 0, 1), config_to_json(config))
        ckpt.close()
    return saved


def walking_stats():
    """Normalisation statistics of a few straight walks at 10 fps."""
    import conftest

    walks = [conftest.walking_joints((0.5, 0.5), (3.0, 2.0 + i), 90, fps=30.0)[::3] for i in range(3)]
    return compute_stats([features_from_joints(w, 10.0)[0] for w in walks])


def write_tiny_workdir(path, data_root: str = "", planner_overrides=()) -> pathlib.Path:
    """planner_overrides: e.g. GOAL_PLANNER (a planner with a goal input and a goal head)."""
    root = pathlib.Path(path)
    for i, (name, config) in enumerate(tiny_configs(data_root, planner_overrides).items()):
        write_train_workdir(config, root / name, seed=i)
    save_stats(root / "stats.npz", walking_stats())
    return root


class HashedTextEncoder:
    """A small deterministic text featuriser for tests: each word -> a fixed random vector (seeded by
    its SHA-256), one position per word. Same interface as encoders.text.TextEncoder.encode."""

    def __init__(self, dim: int = TEXT_DIM):
        self.dim = dim

    def encode(self, texts, max_length=32):
        feats = np.zeros((len(texts), max_length, self.dim), np.float32)
        mask = np.zeros((len(texts), max_length), bool)
        for i, t in enumerate(texts):
            for j, w in enumerate(t.lower().split()[:max_length]):
                seed = int.from_bytes(hashlib.sha256(w.encode()).digest()[:8], "little")
                feats[i, j] = np.random.default_rng(seed).standard_normal(self.dim)
                mask[i, j] = True
        return feats, mask
