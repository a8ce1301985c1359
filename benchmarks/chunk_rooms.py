"""The room of every recorded planner chunk of a split, in the order the eval stream yields them
(`make_eval_iterator` keeps the record order), for intervals that resample rooms, not chunks."""

import numpy as np

from scemos_jax.dataset.reader import open_dataset
from scemos_jax.features import cache
from scemos_jax.train import input_pipeline


def planner_chunk_rooms(cfg, split: str) -> np.ndarray:
    """(M,) scene ids of the split's M planner records."""
    records, _ = input_pipeline.make_source(cfg, "planner", split)
    motion = cache.MotionCache(cache.part_dir(cfg, "motion"))
    ds = open_dataset(str(cfg.data.root))
    return np.array([ds.sequence(motion.sequences[int(i)]["id"]).scene_id for i in records[:, 0]])
