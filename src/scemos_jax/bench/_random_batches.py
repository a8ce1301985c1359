"""Random batches of a task's `batch_spec` as a checkpointable grain stream: for `scemos bench
train` and the tests (timing and wiring need only the shapes). Real runs read the dataset through
`scemos_jax.train.input_pipeline`. Batch i is a pure function of (seed, i), so resumed runs and any
process count see the same data.
"""

from __future__ import annotations

from typing import Any, Mapping

import grain
import numpy as np

# A spec entry is (per-example shape, dtype) or, for integer keys, (shape, dtype, exclusive high).
BatchSpec = Mapping[str, tuple]


def random_batch(spec: BatchSpec, batch: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for key, entry in spec.items():
        shape, dtype = tuple(entry[0]), np.dtype(entry[1])
        full = (batch,) + shape
        if dtype == np.bool_:
            out[key] = rng.random(full) < 0.8
        elif np.issubdtype(dtype, np.integer):
            high = int(entry[2]) if len(entry) > 2 else 2
            out[key] = rng.integers(0, high, size=full).astype(dtype)
        else:
            out[key] = rng.standard_normal(full).astype(dtype)
    return out


def random_data(spec: BatchSpec, seed: int = 0, length: int = 1 << 30):
    """A task `make_data` function: (config, local_batch, process_index, process_count) -> iterator."""

    def make(config: Any, local_batch: int, process_index: int, process_count: int):
        global_batch = local_batch * process_count
        lo, hi = process_index * local_batch, (process_index + 1) * local_batch

        def batch_at(index: int, _):
            full = random_batch(spec, global_batch, np.random.default_rng([seed, index]))
            return {k: v[lo:hi] for k, v in full.items()}

        ds = grain.MapDataset.range(length).map_with_index(batch_at)
        return iter(ds.to_iter_dataset(grain.ReadOptions(num_threads=1, prefetch_buffer_size=2)))

    return make
