"""Shared fixtures: a tiny hand-made dataset (box room, three objects, short walking sequences).

`tiny_dataset` is built once per session with the real DatasetWriter; tests that break a dataset
copy it first (`broken_copy`).

Speed (so the suite stays quick on a 2-core CPU): the session shares one persistent JAX compilation
cache (a fresh temporary folder, removed at the end; set JAX_COMPILATION_CACHE_DIR to use your
own), so that the same
program compiled again (every `train()` call builds new jitted closures; a test's subprocesses
compile what the test already compiled) is loaded instead of recompiled. Executables are keyed on
the program, the XLA flags and the backend, so a hit runs exactly what a compile would give.
The `--durations` report is kept on even when addopts are overridden, and a per-file summary of
the slowest test files follows it.
"""

from __future__ import annotations

import collections
import os
import shutil
import tempfile

_OWN_JAX_CACHE = None
if not os.environ.get("JAX_COMPILATION_CACHE_DIR"):
    _OWN_JAX_CACHE = tempfile.mkdtemp(prefix="scemos-tests-jax-cache-")
    # Set in the environment before jax is imported, so that subprocesses of the tests share it too.
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _OWN_JAX_CACHE
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from scemos_jax.dataset import Annotation, DatasetWriter, SceneMesh, SceneObject

if _OWN_JAX_CACHE is not None:  # in case a plugin imported jax before this file set the environment
    jax.config.update("jax_compilation_cache_dir", _OWN_JAX_CACHE)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)

DEFAULT_DURATIONS = 15  # as in pyproject's addopts; kept when addopts are overridden (-o addopts=)


def pytest_configure(config):
    if getattr(config.option, "durations", None) is None:
        config.option.durations = DEFAULT_DURATIONS


@pytest.hookimpl(trylast=True)
def pytest_terminal_summary(terminalreporter):
    """After pytest's own `--durations` list: the slowest test files (setup + call + teardown)."""
    per_file = collections.Counter()
    for reports in terminalreporter.stats.values():
        for rep in reports:
            if isinstance(getattr(rep, "duration", None), float) and getattr(rep, "nodeid", ""):
                per_file[rep.nodeid.split("::")[0]] += rep.duration
    if per_file:
        terminalreporter.write_sep("=", "slowest test files (seconds, all phases)")
        for path, seconds in per_file.most_common(10):
            terminalreporter.write_line(f"{seconds:8.2f}s {path}")


def pytest_unconfigure(config):
    # xdist workers inherit the controller's JAX_COMPILATION_CACHE_DIR: only its maker removes it.
    if _OWN_JAX_CACHE is not None:
        shutil.rmtree(_OWN_JAX_CACHE, ignore_errors=True)

# A standing 22-joint body (SMPL order), y up, facing +z, left = +x; metres.
REST_POSE = np.array([
    [0.00, 0.93, 0.00], [0.07, 0.84, 0.00], [-0.07, 0.84, 0.00], [0.00, 1.03, -0.01],
    [0.09, 0.48, 0.01], [-0.09, 0.48, 0.01], [0.00, 1.16, -0.01], [0.09, 0.08, -0.03],
    [-0.09, 0.08, -0.03], [0.00, 1.22, 0.00], [0.10, 0.02, 0.10], [-0.10, 0.02, 0.10],
    [0.00, 1.45, -0.01], [0.07, 1.37, -0.01], [-0.07, 1.37, -0.01], [0.00, 1.60, 0.03],
    [0.18, 1.39, -0.02], [-0.18, 1.39, -0.02], [0.21, 1.13, -0.03], [-0.21, 1.13, -0.03],
    [0.22, 0.89, 0.01], [-0.22, 0.89, 0.01],
])


def box_triangles(lo, hi):
    """Vertices (8, 3) and outward faces (12, 3) of an axis-aligned box."""
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    v = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y0, z1], [x0, y0, z1],
                  [x0, y1, z0], [x1, y1, z0], [x1, y1, z1], [x0, y1, z1]], dtype=np.float64)
    f = np.array([[0, 1, 2], [0, 2, 3], [4, 6, 5], [4, 7, 6], [0, 4, 5], [0, 5, 1],
                  [1, 5, 6], [1, 6, 2], [2, 6, 7], [2, 7, 3], [3, 7, 4], [3, 4, 0]], dtype=np.int64)
    return v, f


def box_scene(width=5.0, depth=4.0):
    """A room [0, width] x [0, depth] with floor and four walls, a sofa, a table and a step."""
    parts = []  # (vertices, faces, instance)
    parts.append((np.array([[0, 0, 0], [width, 0, 0], [width, 0, depth], [0, 0, depth]], float),
                  np.array([[0, 2, 1], [0, 3, 2]]), -1))
    for lo, hi in [((0, 0, -0.1), (width, 2.5, 0)), ((0, 0, depth), (width, 2.5, depth + 0.1)),
                   ((-0.1, 0, 0), (0, 2.5, depth)), ((width, 0, 0), (width + 0.1, 2.5, depth))]:
        v, f = box_triangles(lo, hi)
        parts.append((v, f, -1))
    objects = [
        SceneObject(0, "sofa", "blue sofa", (0.15, 0.3, 0.8), (0.5, 0.0, 3.0), (2.5, 0.85, 3.9),
                    {"seat": {"height": 0.45, "center": [1.5, 3.3], "size": [1.8, 0.5], "yaw": float(np.pi)}}),
        SceneObject(1, "table", "brown table", (0.55, 0.35, 0.15), (3.2, 0.0, 1.5), (4.2, 0.75, 2.3)),
        SceneObject(2, "platform", "low grey step", (0.5, 0.55, 0.5), (0.3, 0.0, 0.3), (1.3, 0.2, 1.1),
                    {"step": {"height": 0.2, "center": [0.8, 0.7], "size": [1.0, 0.8], "yaw": 0.0}}),
    ]
    for o in objects:
        v, f = box_triangles(o.bbox_min, o.bbox_max)
        parts.append((v, f, o.instance_id))
    vertices, faces, face_instance, base = [], [], [], 0
    for v, f, inst in parts:
        vertices.append(v)
        faces.append(f + base)
        face_instance.append(np.full(len(f), inst))
        base += len(v)
    mesh = SceneMesh(np.concatenate(vertices).astype(np.float32), np.concatenate(faces).astype(np.int32),
                     np.concatenate(face_instance).astype(np.int32))
    return mesh, objects, {"size": [width, depth], "wall_height": 2.5}


def walking_joints(start, end, frames, fps=30.0):
    """(frames, 22, 3) joints walking in a straight line from start (x, z) to end, legs swinging."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    d = end - start
    yaw = np.arctan2(d[0], d[1])
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])  # body frame (left=x, up=y, fwd=z) -> world
    t = np.arange(frames) / fps
    phase = 2 * np.pi * 1.8 * t
    out = np.repeat(REST_POSE[None], frames, axis=0).copy()
    swing = 0.25 * np.sin(phase)
    for joints, sign in (((4, 7, 10), 1.0), ((5, 8, 11), -1.0)):
        for j, k in zip(joints, (0.5, 1.0, 1.0)):
            out[:, j, 2] += sign * k * swing
            out[:, j, 1] += k * 0.04 * np.maximum(0, sign * np.cos(phase))
    for j, sign in ((18, -1.0), (20, -1.0), (19, 1.0), (21, 1.0)):
        out[:, j, 2] += sign * 0.5 * swing
    out = out @ rot.T
    alpha = np.linspace(0, 1, frames)[:, None]
    root = start[None] * (1 - alpha) + end[None] * alpha
    out[:, :, 0] += root[:, None, 0]
    out[:, :, 2] += root[:, None, 1]
    return out.astype(np.float32)


def write_tiny_dataset(path, overwrite=False):
    """Three scenes (one per split) and four sequences; returns the path."""
    mesh, objects, room = box_scene()
    with DatasetWriter(path, name="tiny", source="hand-made", info={"seed": 0}, overwrite=overwrite) as w:
        for scene_id, split in (("room_a", "train"), ("room_b", "val"), ("room_c", "test")):
            w.add_scene(scene_id, mesh, objects, split, room=room)
        w.add_sequence("a_walk", "room_a", walking_joints((4.0, 0.5), (1.5, 2.6), 60), 30.0, [
            Annotation(0, 40, "walk to the blue sofa", "walk", 0),
            Annotation(40, 60, "stand still", "idle", None)],
            extras={"contact": np.zeros((60, 4), np.float32)})
        w.add_sequence("a_step", "room_a", walking_joints((2.0, 0.6), (0.8, 0.7), 30), 30.0, [
            Annotation(0, 30, "step onto the low grey step", "step_up", 2)],
            extras={"contact": np.ones((30, 4), np.float32)})
        w.add_sequence("b_walk", "room_b", walking_joints((1.0, 2.0), (4.5, 2.8), 45), 30.0, [
            Annotation(0, 45, "walk past the brown table", "walk", 1)],
            extras={"contact": np.zeros((45, 4), np.float32)})
        w.add_sequence("c_walk", "room_c", walking_joints((4.5, 3.5), (2.0, 0.5), 20), 20.0, [
            Annotation(0, 20, "walk away from the sofa", "walk", None)],
            extras={"contact": np.zeros((20, 4), np.float32)})
    return path


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """Path of a valid tiny dataset (do not modify it: copy it with `broken_copy`)."""
    return str(write_tiny_dataset(tmp_path_factory.mktemp("data") / "tiny"))


@pytest.fixture
def broken_copy(tiny_dataset, tmp_path):
    """A fresh copy of the tiny dataset, for tests that break it."""
    dst = tmp_path / "broken"
    shutil.copytree(tiny_dataset, dst)
    return str(dst)
