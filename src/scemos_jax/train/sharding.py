"""One device mesh with a "data" axis: batches split over it, parameters replicated."""

from __future__ import annotations

from typing import Any, Sequence

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from scemos_jax.errors import ScemosError

DATA_AXIS = "data"


def make_mesh(devices: Sequence[jax.Device] | None = None) -> Mesh:
    """A 1-D mesh over `devices` (default: every device of every process, in process order)."""
    devices = list(jax.devices() if devices is None else devices)
    return Mesh(np.asarray(devices), (DATA_AXIS,))


def replicated(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, P())


def batch_sharding(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, P(DATA_AXIS))


def local_batch_size(global_batch: int, mesh: Mesh) -> int:
    """Rows each process loads; the global batch must split evenly over devices and processes."""
    n_dev = mesh.devices.size
    if global_batch % n_dev:
        raise ScemosError(f"config.batch_size={global_batch} does not split over {n_dev} devices")
    return global_batch // jax.process_count()


def shard_batch(local_batch: Any, mesh: Mesh) -> Any:
    """Turn this process's rows of the batch into globally sharded arrays (first axis over "data")."""
    sharding = batch_sharding(mesh)
    n_proc = jax.process_count()

    def one(x):
        x = np.asarray(x)
        global_shape = (x.shape[0] * n_proc,) + x.shape[1:]
        return jax.make_array_from_process_local_data(sharding, x, global_shape)

    return jax.tree.map(one, local_batch)


def replicate(tree: Any, mesh: Mesh) -> Any:
    """Place a host pytree on every device of the mesh."""
    sharding = replicated(mesh)
    if jax.process_count() == 1:
        return jax.device_put(tree, sharding)
    return jax.tree.map(
        lambda x: jax.make_array_from_process_local_data(sharding, np.asarray(x), np.shape(x)), tree)
