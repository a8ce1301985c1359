"""Build one cache part in resumable chunks, on a process pool, and assemble it atomically.

Chunk c (items [c·size, (c+1)·size)) is computed by a top-level function and saved as
`<part>/parts/<c>.npz` (temp name, then rename); an interrupted build resumes at the missing
chunks. Assembly concatenates each named array over the chunks into `<part>/<name>.npy` (again via
a temp name) and writes `meta.json` last, which marks the part complete; the chunks are removed.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import shutil
import sys
from typing import Callable

import numpy as np
from tqdm import tqdm

from scemos_jax.features.cache import META
from scemos_jax.io_utils import atomic_path, atomic_save_npy, atomic_save_npz, atomic_write_json  # noqa: F401 (re-exported)


def _concat_to_npy(paths: list[str], name: str, out_path: str) -> None:
    shapes, dtype = [], None
    for p in paths:
        with np.load(p, allow_pickle=False) as z:
            a = z[name]
            shapes.append(a.shape)
            dtype = a.dtype
    total = sum(s[0] for s in shapes)
    with atomic_path(out_path) as tmp:
        out = np.lib.format.open_memmap(tmp, mode="w+", dtype=dtype, shape=(total,) + tuple(shapes[0][1:]))
        row = 0
        for p, s in zip(paths, shapes):
            with np.load(p, allow_pickle=False) as z:
                out[row:row + s[0]] = z[name]
            row += s[0]
        out.flush()
        del out


def build_chunks(directory: str, num_items: int, chunk_size: int, compute: Callable, args: tuple,
                 desc: str, workers: int = 1, progress: bool = True) -> list[str]:
    """Compute every missing chunk (compute(*args, i0, i1) -> {name: array}); returns the chunk paths."""
    parts = os.path.join(directory, "parts")
    os.makedirs(parts, exist_ok=True)
    bounds = [(i, min(i + chunk_size, num_items)) for i in range(0, max(num_items, 1), chunk_size)]
    paths = [os.path.join(parts, f"{c:06d}.npz") for c in range(len(bounds))]
    todo = [c for c, p in enumerate(paths) if not os.path.isfile(p)]
    bar = tqdm(total=len(bounds), initial=len(bounds) - len(todo), desc=desc, unit="chunk",
               disable=not progress, file=sys.stderr, dynamic_ncols=True)
    try:
        if workers > 1 and len(todo) > 1:
            # spawn: a forked child would inherit JAX's and Embree's threads in an undefined state
            ctx = multiprocessing.get_context("spawn")
            with concurrent.futures.ProcessPoolExecutor(min(workers, len(todo)), mp_context=ctx) as pool:
                futures = {pool.submit(compute, *args, *bounds[c]): c for c in todo}
                for fut in concurrent.futures.as_completed(futures):
                    atomic_save_npz(paths[futures[fut]], fut.result())
                    bar.update(1)
        else:
            for c in todo:
                atomic_save_npz(paths[c], compute(*args, *bounds[c]))
                bar.update(1)
    finally:
        bar.close()
    return paths


def assemble(directory: str, chunk_paths: list[str], names: list[str]) -> None:
    """Concatenate each array `name` over the chunks into `<directory>/<name>.npy`."""
    for name in names:
        _concat_to_npy(chunk_paths, name, os.path.join(directory, f"{name}.npy"))


def chunk_arrays(chunk_paths: list[str], name: str) -> np.ndarray:
    """One small per-chunk array (e.g. lengths) concatenated in memory."""
    out = []
    for p in chunk_paths:
        with np.load(p, allow_pickle=False) as z:
            out.append(z[name])
    return np.concatenate(out) if out else np.zeros((0,))


def finish(directory: str, meta: dict) -> None:
    """Mark the part complete (meta.json) and drop its chunks."""
    atomic_write_json(os.path.join(directory, META), meta)
    shutil.rmtree(os.path.join(directory, "parts"), ignore_errors=True)
