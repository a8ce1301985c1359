"""Load a scene as one validated triangle mesh (metres, y up) from a file or an in-memory object.

Accepted inputs: a path to an OBJ / PLY / GLB / GLTF / OFF / STL file, a `trimesh.Trimesh`, a
`trimesh.Scene` (its geometry is concatenated), a `scemos_jax.dataset.types.SceneMesh`, or any object
with a `.mesh` attribute holding one of those (a dataset Scene). Every problem raises `DataError`
naming the source and what is wrong.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import trimesh

from scemos_jax.errors import DataError

MESH_SUFFIXES = (".obj", ".ply", ".glb", ".gltf", ".off", ".stl")


def _describe(source: Any) -> str:
    return os.fspath(source) if isinstance(source, (str, os.PathLike)) else f"<{type(source).__name__}>"


def _from_file(path: str) -> trimesh.Trimesh:
    if not os.path.exists(path):
        raise DataError(f"{path}: mesh file does not exist")
    if not os.path.isfile(path):
        raise DataError(f"{path}: not a file")
    suffix = os.path.splitext(path)[1].lower()
    if suffix not in MESH_SUFFIXES:
        raise DataError(f"{path}: unsupported mesh format {suffix!r} (use one of {', '.join(MESH_SUFFIXES)})")
    try:
        # process=False keeps vertices and faces exactly as stored; validation is ours.
        loaded = trimesh.load(path, process=False, force=None)
    except Exception as exc:  # trimesh raises many unrelated types on malformed files
        raise DataError(f"{path}: cannot parse mesh ({type(exc).__name__}: {exc})") from exc
    return _to_trimesh(loaded, path)


def _to_trimesh(obj: Any, name: str) -> trimesh.Trimesh:
    if isinstance(obj, trimesh.Trimesh):
        return obj
    if isinstance(obj, trimesh.Scene):
        # dump(concatenate=True) applies each node's transform, so GLB scene graphs land in world space.
        meshes = [g for g in obj.dump(concatenate=False) if isinstance(g, trimesh.Trimesh)]
        if not meshes:
            raise DataError(f"{name}: mesh is empty (the scene holds no triangle geometry)")
        return meshes[0] if len(meshes) == 1 else trimesh.util.concatenate(meshes)
    if hasattr(obj, "vertices") and hasattr(obj, "faces") and hasattr(obj, "face_instance"):
        return trimesh.Trimesh(np.asarray(obj.vertices), np.asarray(obj.faces), process=False, validate=False)
    raise DataError(f"{name}: not a triangle mesh (got {type(obj).__name__})")


def validate_mesh(mesh: trimesh.Trimesh, name: str) -> trimesh.Trimesh:
    """Check that `mesh` has triangles, finite vertices and in-range face indices; returns it."""
    vertices = np.asarray(mesh.vertices)
    faces = np.asarray(mesh.faces)
    if vertices.ndim != 2 or vertices.shape[-1] != 3:
        raise DataError(f"{name}: vertices must have shape (V, 3), got {vertices.shape}")
    if faces.size == 0 or vertices.size == 0:
        raise DataError(f"{name}: mesh is empty ({len(vertices)} vertices, {len(faces)} faces)")
    if faces.ndim != 2 or faces.shape[-1] != 3:
        raise DataError(f"{name}: faces must be triangles with shape (F, 3), got {faces.shape}")
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise DataError(f"{name}: {int(bad.sum())} vertices are NaN or infinite (first at index {int(np.argmax(bad))})")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise DataError(
            f"{name}: face indices out of range [0, {len(vertices)}): min {int(faces.min())}, max {int(faces.max())}"
        )
    return mesh


def load_mesh(source: Any) -> trimesh.Trimesh:
    """Return `source` as one validated `trimesh.Trimesh` (see the module docstring for accepted inputs)."""
    name = _describe(source)
    if isinstance(source, (str, os.PathLike)):
        mesh = _from_file(os.fspath(source))
    elif hasattr(source, "mesh") and not isinstance(source, (trimesh.Trimesh, trimesh.Scene)):
        mesh = _to_trimesh(source.mesh, name)
    else:
        mesh = _to_trimesh(source, name)
    return validate_mesh(mesh, name)
