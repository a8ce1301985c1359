"""The 22 body joints of timeline rows: copied from `human_joints.npy`, or posed with SMPL-X.

TRUMANS's `human_joints.npy` holds 24 joints per frame (SMPL-X joints 0–21, 25, 40); the first 22
are the project's skeleton. Without it, joints are SMPL-X joints 0–21 of `smplx_forward` on
`human_orient` (global orientation), `human_pose` (body pose) and `human_transl`, with one shared
`betas` and zero hand, face and expression parameters.
"""

from __future__ import annotations

import os
from typing import Optional

import numpy as np

from scemos_jax.errors import DataError
from scemos_jax.skeleton import NUM_JOINTS

# Frames posed per jitted call (fixed, so the function compiles once; the last chunk is padded).
SMPLX_CHUNK = 1024


def resolve_smplx_path(path: str, gender: str) -> str:
    """A model file: `path` itself, or `SMPLX_<GENDER>.npz` inside the folder `path`."""
    if os.path.isdir(path):
        path = os.path.join(path, f"SMPLX_{gender.upper()}.npz")
    if not os.path.isfile(path):
        raise DataError(f"{path}: SMPL-X model file not found (pass --smplx-model FILE.npz or a folder "
                        f"holding SMPLX_{gender.upper()}.npz)")
    return path


class SmplxJoints:
    """Poses SMPL-X body joints 0–21 for batches of frames with one fixed body shape.

    Equal to `smplx_forward(...)[1][:, :22]` (a test says so) but cheaper: body joints depend only
    on the rest joints of the shape and the 22 body rotations, so the rest joints are regressed
    once and no vertices are skinned.
    """

    def __init__(self, model_path: str, betas: Optional[np.ndarray] = None):
        import jax
        import jax.numpy as jnp

        from scemos_jax.body.smplx import load_smplx, pose_body_joints, rest_joints

        model = load_smplx(model_path, num_betas=10)
        b = np.zeros(model.num_betas, np.float32)
        if betas is not None:
            betas = np.asarray(betas, np.float32).reshape(-1)
            if len(betas) > model.num_betas:
                raise DataError(f"--betas: {len(betas)} values, the model has {model.num_betas} shape directions")
            b[:len(betas)] = betas
        self.betas = b
        rest = rest_joints(model, jnp.asarray(b), NUM_JOINTS)
        self._jnp = jnp

        def body(orient, pose, transl):
            return pose_body_joints(model, rest, orient, pose, transl)

        self._fn = jax.jit(body)

    def __call__(self, orient: np.ndarray, pose: np.ndarray, transl: np.ndarray) -> np.ndarray:
        """(T, 22, 3) float32 joints from orient (T, 3), pose (T, 63), transl (T, 3)."""
        t = len(orient)
        out = np.empty((t, NUM_JOINTS, 3), np.float32)
        jnp = self._jnp
        for lo in range(0, t, SMPLX_CHUNK):
            hi = min(t, lo + SMPLX_CHUNK)

            def pad(a):
                a = np.asarray(a[lo:hi], np.float32)
                return jnp.asarray(np.concatenate([a, np.zeros((SMPLX_CHUNK - len(a),) + a.shape[1:], np.float32)]))

            out[lo:hi] = np.asarray(self._fn(pad(orient), pad(pose), pad(transl)))[:hi - lo]
        return out


def rows_joints(arrays: dict, start: int, stop: int, smplx: Optional[SmplxJoints]) -> np.ndarray:
    """(stop - start, 22, 3) float32 world joints of timeline rows [start, stop)."""
    if smplx is None:
        return np.asarray(arrays["human_joints.npy"][start:stop, :NUM_JOINTS], np.float32)
    return smplx(arrays["human_orient.npy"][start:stop], arrays["human_pose.npy"][start:stop],
                 arrays["human_transl.npy"][start:stop])
