"""`scemos bench features`: frames/s of features_from_joints and joints_from_features.

Host path: one (T, 22, 3) sequence in float64 numpy. Jitted path: a (B, T, 22, 3) float32 batch
under `jax.jit` (compile time excluded, reported separately). Motions are procedural random walks.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from scemos_jax import kinematics, motion, rotations, skeleton

HELP = "frames/s of the motion feature encoder and decoder (numpy host path and jitted batch path)"

FPS = 30.0
HOST_FRAMES = 2000
BATCH, BATCH_FRAMES = 32, 200


def _walk(rng, frames):
    """A rest-pose body walking a random curvy path with swinging limbs: (frames, 22, 3) float64."""
    t = np.arange(frames) / FPS
    local = np.broadcast_to(np.eye(3), (frames, 22, 3, 3)).copy()
    for j, sign in ((1, 1.0), (2, -1.0), (4, -0.5), (5, 0.5), (16, 1.0), (17, -1.0)):
        local[:, j] = rotations.axis_angle_to_matrix(np.stack([sign * 0.5 * np.sin(2 * np.pi * t), 0 * t, 0 * t], -1))
    yaw = np.cumsum(rng.normal(scale=0.05, size=frames))
    local[:, 0] = rotations.yaw_to_matrix(yaw)
    xz = np.cumsum(np.stack([np.sin(yaw), np.cos(yaw)], -1) * 1.2 / FPS, 0)
    root = np.stack([xz[:, 0], np.full(frames, skeleton.REST_PELVIS_HEIGHT), xz[:, 1]], -1)
    return kinematics.forward_kinematics(local, root, skeleton.rest_template())


def _best(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return min(times)


def run(args) -> list[dict]:
    repeats = max(1, int(getattr(args, "repeats", 5) or 5))
    rng = np.random.default_rng(0)
    results = []
    joints = _walk(rng, HOST_FRAMES)
    feats, origin = motion.features_from_joints(joints, FPS)
    n = HOST_FRAMES - 1
    for name, fn in (("features_from_joints", lambda: motion.features_from_joints(joints, FPS)[0]),
                     ("joints_from_features", lambda: motion.joints_from_features(feats, origin, FPS))):
        sec = _best(fn, repeats)
        results.append({"bench": "features", "fn": name, "path": "numpy float64 host", "batch": 1,
                        "frames": n, "seconds": round(sec, 5), "frames_per_s": round(n / sec, 1)})

    batch = jnp.asarray(np.stack([_walk(rng, BATCH_FRAMES) for _ in range(BATCH)]), jnp.float32)
    enc = jax.jit(lambda j: motion.features_from_joints(j, FPS))
    dec = jax.jit(lambda f, o: motion.joints_from_features(f, o, FPS))
    t0 = time.perf_counter()
    bf, bo = jax.block_until_ready(enc(batch))
    compile_enc = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(dec(bf, bo))
    compile_dec = time.perf_counter() - t0
    n = BATCH * (BATCH_FRAMES - 1)
    for name, fn, compile_s in (("features_from_joints", lambda: enc(batch)[0], compile_enc),
                                ("joints_from_features", lambda: dec(bf, bo), compile_dec)):
        sec = _best(fn, repeats)
        results.append({"bench": "features", "fn": name, "path": "jax.jit float32 batch", "batch": BATCH,
                        "frames": n, "seconds": round(sec, 5), "frames_per_s": round(n / sec, 1),
                        "first_call_s": round(compile_s, 3), "device": str(jax.devices()[0])})
    return results
