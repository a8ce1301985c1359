"""The 22 body joints of timeline rows: copied from `human_joints.npy`, or posed with SMPL-X.

TRUMANS's `human_joints.npy` holds 24 joints per frame (SMPL-X joints 0–21, 25, 40); the first 22
are the project's skeleton. Without it, joints are SMPL-X joints 0–21 of `smplx_forward` on
`human_orient` (global orientation), `human_pose` (body pose) and `human_transl`, with the body
shape of `betas.npy` (one shape, or one per frame) or of `--betas` (zeros by default), and zero
hand, face and expression parameters. `smplx_fit` measures how well these reproduce
`human_joints.npy` where a release ships both.
"""

from __future__ import annotations

import os
from typing import Optional

import numpy as np

from scemos_jax.errors import DataError
from scemos_jax.skeleton import NUM_JOINTS

# Frames posed per jitted call (fixed, so the function compiles once; the last chunk is padded).
SMPLX_CHUNK = 1024
# Rows compared by smplx_fit (evenly spaced over the imported rows).
FIT_ROWS = 2048


def resolve_smplx_path(path: str, gender: str) -> str:
    """A model file: `path` itself, or `SMPLX_<GENDER>.npz` inside the folder `path`."""
    if os.path.isdir(path):
        path = os.path.join(path, f"SMPLX_{gender.upper()}.npz")
    if not os.path.isfile(path):
        raise DataError(f"{path}: SMPL-X model file not found (pass --smplx-model FILE.npz or a folder "
                        f"holding SMPLX_{gender.upper()}.npz)")
    return path


class SmplxJoints:
    """Poses SMPL-X body joints 0–21 for batches of frames, one shared body shape or one per frame.

    Equal to `smplx_forward(...)[1][:, :22]` (a test says so) but cheaper: body joints depend only
    on the rest joints of the shape and the 22 body rotations, so no vertex is skinned.
    betas: None (zeros), (B,) shared, or (N, B) per timeline row (indexed by `rows_joints`).
    """

    def __init__(self, model_path: str, betas: Optional[np.ndarray] = None):
        import jax
        import jax.numpy as jnp

        from scemos_jax.body.smplx import load_smplx, pose_body_joints, rest_joints

        model = load_smplx(model_path, num_betas=10)
        betas = np.zeros(0, np.float32) if betas is None else np.asarray(betas, np.float32)
        if betas.shape[-1] > model.num_betas:
            raise DataError(f"betas: {betas.shape[-1]} values, the model has {model.num_betas} shape directions")
        padded = np.zeros(betas.shape[:-1] + (model.num_betas,), np.float32)
        padded[..., :betas.shape[-1]] = betas
        self.betas = padded                  # (10,) shared or (N, 10) per row
        self.per_frame = padded.ndim == 2
        self._jnp = jnp

        def body(orient, pose, transl, b):
            return pose_body_joints(model, rest_joints(model, b, NUM_JOINTS), orient, pose, transl)

        self._fn = jax.jit(body)

    def __call__(self, orient: np.ndarray, pose: np.ndarray, transl: np.ndarray,
                 betas: Optional[np.ndarray] = None) -> np.ndarray:
        """(T, 22, 3) float32 joints from orient (T, 3), pose (T, 63), transl (T, 3); betas (T, 10)
        for per-frame shapes (else the shared shape)."""
        t = len(orient)
        out = np.empty((t, NUM_JOINTS, 3), np.float32)
        jnp = self._jnp
        shape = self.betas if betas is None else betas
        for lo in range(0, t, SMPLX_CHUNK):
            hi = min(t, lo + SMPLX_CHUNK)

            def pad(a):
                a = np.asarray(a[lo:hi], np.float32)
                return jnp.asarray(np.concatenate([a, np.zeros((SMPLX_CHUNK - len(a),) + a.shape[1:], np.float32)]))

            b = pad(shape) if shape.ndim == 2 else jnp.asarray(shape)
            out[lo:hi] = np.asarray(self._fn(pad(orient), pad(pose), pad(transl), b))[:hi - lo]
        return out


def rows_joints(arrays: dict, start: int, stop: int, smplx: Optional[SmplxJoints]) -> np.ndarray:
    """(stop - start, 22, 3) float32 world joints of timeline rows [start, stop)."""
    if smplx is None:
        return np.asarray(arrays["human_joints.npy"][start:stop, :NUM_JOINTS], np.float32)
    return smplx(arrays["human_orient.npy"][start:stop], arrays["human_pose.npy"][start:stop],
                 arrays["human_transl.npy"][start:stop], smplx.betas[start:stop] if smplx.per_frame else None)


def smplx_fit(arrays: dict, rows: np.ndarray, smplx: SmplxJoints) -> dict:
    """How SMPL-X joints 0–21 of timeline `rows` match `human_joints.npy[:, :22]` (metres).

    Returns {"frames", "mean_m", "p99_m", "max_m", "under_1mm"} over per-joint distances
    (under_1mm: the largest one is below 1 mm).
    """
    rows = np.asarray(rows, np.int64)
    take = lambda name: np.asarray(arrays[name][rows])  # noqa: E731  (fancy indexing a memmap copies)
    got = smplx(take("human_orient.npy"), take("human_pose.npy"), take("human_transl.npy"),
                smplx.betas[rows] if smplx.per_frame else None)
    want = np.asarray(arrays["human_joints.npy"][rows, :NUM_JOINTS], np.float32)
    d = np.linalg.norm(got.astype(np.float64) - want, axis=-1)
    return {"frames": int(len(rows)), "mean_m": float(d.mean()), "p99_m": float(np.percentile(d, 99)),
            "max_m": float(d.max()), "under_1mm": bool(d.max() < 1e-3)}
