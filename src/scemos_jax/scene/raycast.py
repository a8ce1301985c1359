"""Vertical ray casting with Embree (embreex), chunked across threads.

embreex releases the GIL inside `EmbreeScene.run`, so contiguous chunks of a large ray batch run in
parallel on a small thread pool. All arrays are float32 in metres, y up.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import trimesh
from embreex import mesh_construction, rtcore_scene

# Below this many rays a second thread costs more than it saves.
PARALLEL_MIN_RAYS = 32768
# Upper bound on one embreex call, so scratch arrays stay small (about 40 MB per call).
MAX_CHUNK_RAYS = 1 << 20
# Embree reports a miss with tfar left at its initial value (about 1e37).
MISS_DISTANCE = 1e30


def default_threads() -> int:
    return max(1, min(2, os.cpu_count() or 1))


class VerticalCaster:
    """Casts rays straight down (or up) through an Embree scene built once from a mesh.

    mesh: a validated `trimesh.Trimesh`. threads: worker threads for large batches.
    """

    def __init__(self, mesh: trimesh.Trimesh, threads: int | None = None):
        self.threads = default_threads() if threads is None else max(1, int(threads))
        self._scene = rtcore_scene.EmbreeScene()
        self._vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float32)
        self._faces = np.ascontiguousarray(mesh.faces, dtype=np.int32)
        # The TriangleMesh must stay referenced while the scene lives.
        self._geometry = mesh_construction.TriangleMesh(self._scene, self._vertices, self._faces)
        # Embree commits lazily on the first run; do it here so threads never race on the commit.
        self._scene.run(np.zeros((1, 3), np.float32), np.array([[0.0, -1.0, 0.0]], np.float32))
        self._pool: ThreadPoolExecutor | None = None
        self._dirs: dict[tuple[int, float], np.ndarray] = {}

    def _directions(self, n: int, dy: float) -> np.ndarray:
        # Direction arrays are constant, so one per (size, sign) is cached and reused.
        key = (n, dy)
        d = self._dirs.get(key)
        if d is None:
            d = np.zeros((n, 3), np.float32)
            d[:, 1] = dy
            if len(self._dirs) > 8:
                self._dirs.clear()
            self._dirs[key] = d
        return d

    def _run_one(self, origins: np.ndarray, dy: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        out = self._scene.run(origins, self._directions(len(origins), dy), output=1)
        return out["tfar"], out["primID"], out["Ng"][:, 1]

    def cast(self, origins: np.ndarray, dy: float = -1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """First hits of vertical rays.

        origins: (R, 3) float32 C-contiguous. dy: -1 casts down, +1 up.
        Returns (distance (R,) float32 metres, >= MISS_DISTANCE on a miss; primitive id (R,) int32,
        -1 on a miss; geometric normal's y (R,) float32, unnormalised, for orientation tests).
        """
        origins = np.ascontiguousarray(origins, dtype=np.float32)
        r = len(origins)
        if r == 0:
            return np.zeros(0, np.float32), np.zeros(0, np.int32), np.zeros(0, np.float32)
        n_chunks = 1 if (self.threads == 1 or r < PARALLEL_MIN_RAYS) else self.threads
        n_chunks = max(n_chunks, -(-r // MAX_CHUNK_RAYS))
        if n_chunks == 1:
            return self._run_one(origins, dy)
        bounds = np.linspace(0, r, n_chunks + 1).astype(np.int64)
        pieces = [origins[a:b] for a, b in zip(bounds[:-1], bounds[1:])]
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="embree")
        results = list(self._pool.map(lambda p: self._run_one(p, dy), pieces))
        return tuple(np.concatenate([res[k] for res in results]) for k in range(3))  # type: ignore[return-value]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __del__(self):
        pool = getattr(self, "_pool", None)
        if pool is not None:
            pool.shutdown(wait=False)
