"""Mesh loading: formats, scenes concatenated, and clear errors naming the file."""

import numpy as np
import pytest
import trimesh

from scemos_jax.dataset.types import SceneMesh
from scemos_jax.errors import DataError
from scemos_jax.scene.mesh_io import load_mesh


def two_boxes():
    a = trimesh.creation.box((1, 1, 1))
    b = trimesh.creation.box((0.5, 0.5, 0.5), transform=trimesh.transformations.translation_matrix((2, 0.25, 0)))
    return a, b


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".glb"])
def test_round_trip_formats_concatenate_scenes(tmp_path, suffix):
    a, b = two_boxes()
    path = tmp_path / f"scene{suffix}"
    trimesh.Scene([a, b]).export(path) if suffix == ".glb" else trimesh.util.concatenate([a, b]).export(path)
    mesh = load_mesh(path)
    assert isinstance(mesh, trimesh.Trimesh)
    assert len(mesh.faces) == len(a.faces) + len(b.faces)
    np.testing.assert_allclose(mesh.bounds, [[-0.5, -0.5, -0.5], [2.25, 0.5, 0.5]], atol=1e-6)


def test_accepts_scene_mesh_and_objects_with_mesh():
    a, _ = two_boxes()
    sm = SceneMesh(a.vertices.astype(np.float32), a.faces.astype(np.int32), np.zeros(len(a.faces), np.int32))
    assert len(load_mesh(sm).faces) == 12

    class Holder:
        mesh = a

    assert load_mesh(Holder()) is a


def test_missing_file(tmp_path):
    with pytest.raises(DataError, match=r"nope\.obj: mesh file does not exist"):
        load_mesh(tmp_path / "nope.obj")


def test_unparsable_or_empty_file(tmp_path):
    path = tmp_path / "broken.ply"
    path.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\nGARBAGE")
    with pytest.raises(DataError, match="broken.ply"):
        load_mesh(path)
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing here\n")
    with pytest.raises(DataError, match=r"empty\.obj: .*empty"):
        load_mesh(empty)


def test_unsupported_suffix(tmp_path):
    path = tmp_path / "scene.xyz"
    path.write_text("1 2 3\n")
    with pytest.raises(DataError, match="unsupported mesh format"):
        load_mesh(path)


def test_nan_vertices_named(tmp_path):
    path = tmp_path / "nan.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    with pytest.raises(DataError, match=r"nan\.obj: 1 vertices are NaN or infinite"):
        load_mesh(path)


def test_out_of_range_faces():
    m = trimesh.Trimesh(np.zeros((3, 3)), np.array([[0, 1, 5]]), process=False, validate=False)
    with pytest.raises(DataError, match="out of range"):
        load_mesh(m)
    with pytest.raises(DataError, match="empty"):
        load_mesh(trimesh.Trimesh())
