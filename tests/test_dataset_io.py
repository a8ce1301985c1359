"""DatasetWriter and open_dataset: round trip, determinism, streaming, input checks, atomicity."""

from __future__ import annotations

import hashlib
import os

import numpy as np
import pytest

from conftest import box_scene, walking_joints, write_tiny_dataset
from scemos_jax.dataset import Annotation, DatasetWriter, SceneObject, open_dataset, validate_dataset
from scemos_jax.dataset.writer import npy_header
from scemos_jax.errors import DataError


def _tree_digest(root):
    h = hashlib.sha256()
    for dirpath, dirnames, filenames in sorted(os.walk(root)):
        dirnames.sort()
        for name in sorted(filenames):
            path = os.path.join(dirpath, name)
            h.update(os.path.relpath(path, root).encode())
            with open(path, "rb") as f:
                h.update(f.read())
    return h.hexdigest()


def test_round_trip_joints_annotations_and_scene(tiny_dataset):
    ds = open_dataset(tiny_dataset)
    assert len(ds) == 4 and ds.num_frames == 60 + 30 + 45 + 20
    assert ds.splits == {"train": ["room_a"], "val": ["room_b"], "test": ["room_c"]}
    assert ds.info == {"seed": 0} and ds.name == "tiny"
    seq = ds.sequence("a_walk")
    np.testing.assert_array_equal(seq.joints, walking_joints((4.0, 0.5), (1.5, 2.6), 60))
    assert seq.joints.dtype == np.float32 and seq.joints.shape == (60, 22, 3)
    assert isinstance(ds._joints, np.memmap)
    assert seq.split == "train" and seq.fps == 30.0 and seq.scene_id == "room_a"
    assert seq.annotations == [Annotation(0, 40, "walk to the blue sofa", "walk", 0),
                               Annotation(40, 60, "stand still", "idle", None)]
    np.testing.assert_array_equal(ds.sequence("a_step").extra("contact"), np.ones((30, 4), np.float32))
    c = ds.sequence("c_walk")
    assert c.fps == 20.0 and c.duration == pytest.approx(1.0)
    mesh, objects, room = box_scene()
    scene = ds.scene("room_a")
    assert scene.objects == objects and scene.room == room and scene.split == "train"
    assert scene.object(2).label == "platform"
    np.testing.assert_array_equal(scene.raw.faces, mesh.faces)
    np.testing.assert_array_equal(scene.raw.face_instance, mesh.face_instance)
    tm = scene.mesh
    assert tm is ds.scene("room_a").mesh  # cached per scene
    assert tm.faces.shape == mesh.faces.shape and len(tm.vertices) == len(mesh.vertices)  # process=False
    sofa = tm.visual.face_colors[mesh.face_instance == 0][0, :3]
    np.testing.assert_array_equal(sofa, np.round(np.array(objects[0].color) * 255).astype(np.uint8))
    room_rgb = tm.visual.face_colors[mesh.face_instance == -1][:, :3]
    assert np.all(room_rgb == room_rgb[0]) and abs(int(room_rgb[0, 0]) - int(room_rgb[0, 2])) < 10


def test_sequences_by_split_and_lookup_errors(tiny_dataset):
    ds = open_dataset(tiny_dataset)
    assert [s.id for s in ds.sequences("train")] == ["a_walk", "a_step"]
    assert [s.id for s in ds.sequences()] == ["a_walk", "a_step", "b_walk", "c_walk"]
    assert ds.scene_ids() == ["room_a", "room_b", "room_c"] and ds.scene_ids("val") == ["room_b"]
    with pytest.raises(DataError, match="no sequence 'nope'"):
        ds.sequence("nope")
    with pytest.raises(DataError, match="no split 'training'"):
        list(ds.sequences("training"))
    with pytest.raises(DataError, match="no extra array 'betas'"):
        ds.sequence("a_walk").extra("betas")


def test_same_inputs_give_byte_identical_dataset(tmp_path, tiny_dataset):
    again = write_tiny_dataset(tmp_path / "again")
    assert _tree_digest(again) == _tree_digest(tiny_dataset)


def test_streamed_npy_header_is_what_numpy_writes_reads(tmp_path):
    for shape, dtype in (((7, 22, 3), np.float32), ((123456789, 4), np.uint8), ((0, 2), np.float64)):
        path = tmp_path / "a.npy"
        data = np.arange(int(np.prod(shape[1:])) * min(shape[0], 7), dtype=dtype).reshape((-1,) + shape[1:])
        with open(path, "wb") as f:
            f.write(npy_header(dtype, (len(data),) + shape[1:]))
            f.write(data.tobytes())
        np.testing.assert_array_equal(np.load(path), data)
        assert len(npy_header(dtype, shape)) % 64 == 0


def test_writer_streams_joints_to_disk(tmp_path):
    mesh, objects, room = box_scene()
    with DatasetWriter(tmp_path / "d", name="s", source="test") as w:
        w.add_scene("r", mesh, objects, "train")
        joints_file = os.path.join(w._tmp, "motions", "joints.npy")
        for i in range(3):
            w.add_sequence(f"s{i}", "r", walking_joints((1, 1), (3, 2), 50), 30, [])
            w._joints._file.flush()
            # Frames are on disk as soon as they are added, not kept in memory.
            assert os.path.getsize(joints_file) == 128 + (i + 1) * 50 * 22 * 3 * 4
    assert validate_dataset(tmp_path / "d") == []


def _writer_error(tmp_path, action):
    mesh, objects, room = box_scene()
    with pytest.raises(DataError) as info:
        with DatasetWriter(tmp_path / "d", name="x", source="test") as w:
            w.add_scene("r", mesh, objects, "train")
            action(w, mesh, objects)
    assert not os.path.exists(tmp_path / "d")
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".d.tmp")]  # temp folder removed
    return str(info.value)


J = walking_joints((1, 1), (3, 2), 20)


@pytest.mark.parametrize("action, message", [
    (lambda w, m, o: w.add_sequence("s", "r", J[:, :21], 30, []), r"joints must have shape \(T, 22, 3\)"),
    (lambda w, m, o: w.add_sequence("s", "r", np.where(np.arange(20)[:, None, None] == 7, np.nan, J), 30, []),
     "NaN or inf at frame 7"),
    (lambda w, m, o: w.add_sequence("s", "nowhere", J, 30, []), "unknown scene 'nowhere'"),
    (lambda w, m, o: w.add_sequence("s", "r", J, 0, []), "fps must be a positive number"),
    (lambda w, m, o: w.add_sequence("s", "r", J, 30, [Annotation(5, 21, "go", "walk")]),
     r"frames \[5, 21\) are not a non-empty range inside \[0, 20\)"),
    (lambda w, m, o: w.add_sequence("s", "r", J, 30, [Annotation(5, 5, "go", "walk")]), "non-empty range"),
    (lambda w, m, o: w.add_sequence("s", "r", J, 30, [Annotation(0, 5, "go", "dance")]), "unknown action 'dance'"),
    (lambda w, m, o: w.add_sequence("s", "r", J, 30, [Annotation(0, 5, "go", "walk", 9)]),
     "target 9 is not an object instance"),
    (lambda w, m, o: w.add_sequence("s", "r", J, 30, [Annotation(0, 5, " ", "walk")]), "text is empty"),
    (lambda w, m, o: w.add_sequence("s", "r", J, 30, [], extras={"c": np.zeros((19, 4))}), "must be per-frame with 20 rows"),
    (lambda w, m, o: (w.add_sequence("s", "r", J, 30, [], extras={"c": np.zeros((20, 4))}),
                      w.add_sequence("t", "r", J, 30, [])), "differ from the first sequence"),
    (lambda w, m, o: (w.add_sequence("s", "r", J, 30, []), w.add_sequence("s", "r", J, 30, [])), "added twice"),
    (lambda w, m, o: w.add_sequence("bad/id", "r", J, 30, []), "sequence id 'bad/id' is not valid"),
    (lambda w, m, o: w.add_scene("r", m, o, "train"), "scene 'r': added twice"),
    (lambda w, m, o: w.add_scene("q", m, o, "dev"), "split 'dev' is not one of"),
    (lambda w, m, o: w.add_scene("q", type(m)(m.vertices, m.faces + 1000, m.face_instance), o, "val"),
     "face indices must lie in"),
    (lambda w, m, o: w.add_scene("q", type(m)(m.vertices, m.faces, m.face_instance[:-1]), o, "val"),
     "face_instance must be integers of shape"),
    (lambda w, m, o: w.add_scene("q", m, o[:2], "val"), r"face_instance names instance ids with no object: \[2\]"),
    (lambda w, m, o: w.add_scene("q", m, o + [SceneObject(7, "stool", "red stool", (1, 0, 0), (0, 0, 0), (1, 1, 1))],
                                 "val"), r"objects \[7\] have no faces"),
    (lambda w, m, o: w.add_scene("q", m, [SceneObject(0, "sofa", "s", (2, 0, 0), (0, 0, 0), (1, 1, 1))] + o[1:],
                                 "val"), "is not RGB in"),
])
def test_writer_rejects_bad_input(tmp_path, action, message):
    import re
    assert re.search(message, _writer_error(tmp_path, action))


def test_writer_refuses_to_overwrite_unless_asked(tmp_path):
    path = write_tiny_dataset(tmp_path / "d")
    with pytest.raises(DataError, match="already exists"):
        write_tiny_dataset(path)
    before = _tree_digest(path)
    write_tiny_dataset(path, overwrite=True)
    assert _tree_digest(path) == before and validate_dataset(path) == []


def test_failed_overwrite_keeps_the_old_dataset(tmp_path):
    path = write_tiny_dataset(tmp_path / "d")
    before = _tree_digest(path)
    with pytest.raises(RuntimeError):
        with DatasetWriter(path, name="x", source="test", overwrite=True) as w:
            mesh, objects, _ = box_scene()
            w.add_scene("r", mesh, objects, "train")
            raise RuntimeError("generator crashed")
    assert _tree_digest(path) == before
    assert sorted(os.listdir(tmp_path)) == ["d"]


def test_open_dataset_errors_name_the_file(tmp_path, broken_copy):
    with pytest.raises(DataError, match="no such dataset folder"):
        open_dataset(tmp_path / "missing")
    os.truncate(os.path.join(broken_copy, "motions", "joints.npy"), 1000)
    with pytest.raises(DataError, match=r"joints\.npy: unreadable or truncated"):
        open_dataset(broken_copy)
    with open(os.path.join(broken_copy, "dataset.json"), "w") as f:
        f.write('{"format": "scemos-dataset", "version": 99}')
    with pytest.raises(DataError, match=r"dataset\.json: unsupported format version 99"):
        open_dataset(broken_copy)
