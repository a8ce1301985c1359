"""validate_dataset and `scemos check-data` on a valid dataset and on datasets broken in every way."""

from __future__ import annotations

import json
import os
import re
import shutil
import zipfile

import numpy as np
import pytest

from scemos_jax.cli import main
from scemos_jax.dataset import validate_dataset
from scemos_jax.dataset.writer import write_npz


def _edit_json(root, rel, fn):
    path = os.path.join(root, rel)
    with open(path) as f:
        data = json.load(f)
    fn(data)  # edits in place
    with open(path, "w") as f:
        json.dump(data, f)


def _edit_seq(name, fn):
    def edit(records):
        for r in records:
            if r["id"] == name:
                fn(r)
    return edit


def _edit_mesh(root, scene, fn):
    path = os.path.join(root, "scenes", scene, "mesh.npz")
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    fn(arrays)
    write_npz(path, arrays)


def _set_row(root, row, value):
    mm = np.load(os.path.join(root, "motions", "joints.npy"), mmap_mode="r+")
    mm[row] = value
    mm.flush()
    del mm


def _rewrite_joints(root, fn):
    path = os.path.join(root, "motions", "joints.npy")
    np.save(path, fn(np.load(path)))


def _break(root, how):
    """Apply one named breakage to a dataset copy."""
    ds, seqs = "dataset.json", "motions/sequences.json"
    {
        "truncate_joints": lambda: os.truncate(os.path.join(root, "motions/joints.npy"), 5000),
        "delete_scene": lambda: shutil.rmtree(os.path.join(root, "scenes/room_b")),
        "nan_joints": lambda: _set_row(root, 90 + 3, np.nan),  # frame 3 of b_walk (rows 90..134)
        "text_span": lambda: _edit_json(root, seqs, _edit_seq("b_walk", lambda r: r["annotations"][0].update(end=999))),
        "bad_version": lambda: _edit_json(root, ds, lambda d: d.update(version=2)),
        "bad_format": lambda: _edit_json(root, ds, lambda d: d.update(format="my-format")),
        "missing_split": lambda: _edit_json(root, ds, lambda d: d["splits"].pop("val")),
        "empty_split": lambda: _edit_json(root, ds, lambda d: d["splits"].update(val=[])),
        "scene_twice": lambda: _edit_json(root, ds, lambda d: d["splits"]["test"].append("room_a")),
        "unknown_split": lambda: _edit_json(root, ds, lambda d: d["splits"].update(dev=d["splits"].pop("val"))),
        "no_splits": lambda: _edit_json(root, ds, lambda d: d.pop("splits")),
        "float64_joints": lambda: _rewrite_joints(root, lambda a: a.astype(np.float64)),
        "joints_shape": lambda: _rewrite_joints(root, lambda a: a[:, :21]),
        "num_frames": lambda: _edit_json(root, ds, lambda d: d.update(num_frames=999)),
        "face_range": lambda: _edit_mesh(root, "room_a", lambda a: a["faces"].__setitem__((0, 0), 10_000)),
        "face_instance_len": lambda: _edit_mesh(root, "room_a", lambda a: a.update(face_instance=a["face_instance"][:-2])),
        "face_instance_id": lambda: _edit_mesh(root, "room_c", lambda a: a["face_instance"].__setitem__(-1, 42)),
        "vertices_nan": lambda: _edit_mesh(root, "room_c", lambda a: a["vertices"].__setitem__((0, 1), np.nan)),
        "mesh_missing_array": lambda: _edit_mesh(root, "room_b", lambda a: a.pop("faces")),
        "unknown_action": lambda: _edit_json(root, seqs, _edit_seq("a_walk", lambda r: r["annotations"][1].update(action="fly"))),
        "bad_target": lambda: _edit_json(root, seqs, _edit_seq("a_step", lambda r: r["annotations"][0].update(target=17))),
        "unknown_scene_ref": lambda: _edit_json(root, seqs, _edit_seq("c_walk", lambda r: r.update(scene_id="room_z"))),
        "offset_beyond": lambda: _edit_json(root, seqs, _edit_seq("c_walk", lambda r: r.update(offset=150))),
        "overlap": lambda: _edit_json(root, seqs, _edit_seq("a_step", lambda r: r.update(offset=50))),
        "bad_fps": lambda: _edit_json(root, seqs, _edit_seq("a_step", lambda r: r.update(fps=-30))),
        "dup_seq": lambda: _edit_json(root, seqs, _edit_seq("a_step", lambda r: r.update(id="a_walk"))),
        "bad_json": lambda: open(os.path.join(root, seqs), "w").write("[{"),
        "missing_sequences": lambda: os.remove(os.path.join(root, seqs)),
        "scene_split_mismatch": lambda: _edit_json(root, "scenes/room_c/scene.json", lambda d: d.update(split="val")),
        "scene_id_mismatch": lambda: _edit_json(root, "scenes/room_c/scene.json", lambda d: d.update(id="room_q")),
        "bad_color": lambda: _edit_json(root, "scenes/room_a/scene.json", lambda d: d["objects"][0].update(color=[2, 0, 0])),
        "stray_scene": lambda: shutil.copytree(os.path.join(root, "scenes/room_a"), os.path.join(root, "scenes/room_x")),
        "extra_truncated": lambda: os.truncate(os.path.join(root, "motions/extra/contact.npy"), 300),
        "extra_undeclared": lambda: np.save(os.path.join(root, "motions/extra/betas.npy"), np.zeros((155, 10), np.float32)),
        "extra_nan": lambda: (lambda mm: (mm.__setitem__((140, 2), np.inf), mm.flush()))(
            np.load(os.path.join(root, "motions/extra/contact.npy"), mmap_mode="r+")),
        "num_sequences": lambda: _edit_json(root, ds, lambda d: d.update(num_sequences=5)),
    }[how]()


# (breakage, file the problem must name, regex its message must match)
CASES = [
    ("truncate_joints", "motions/joints.npy", r"truncated: 5000 bytes, its header \(shape \(155, 22, 3\), float32\) needs 41048"),
    ("delete_scene", "scenes/room_b", r"scene listed in split 'val' of dataset.json is missing"),
    ("delete_scene", "motions/sequences.json", r"sequence 'b_walk': scene 'room_b' has no scene folder"),
    ("nan_joints", "motions/joints.npy", r"sequence 'b_walk': NaN or inf values in 1 frames \(first: frame 3 of the sequence, row 93\)"),
    ("text_span", "motions/sequences.json", r"sequence 'b_walk' annotation 0: text span \[0, 999\) is out of range: the sequence has frames \[0, 45\)"),
    ("bad_version", "dataset.json", r"unsupported format version 2; this scemos reads versions 1..1"),
    ("bad_format", "dataset.json", r"format marker is 'my-format', expected 'scemos-dataset'"),
    ("missing_split", "scenes/room_b", r"scene folder is not listed in any split"),
    ("missing_split", "motions/sequences.json", r"sequence 'b_walk': scene 'room_b' is not in any split"),
    ("missing_split", "dataset.json", r"num_scenes = 3 but the splits list 2 scenes"),
    ("empty_split", "dataset.json", r"split 'val' is empty"),
    ("scene_twice", "dataset.json", r"scene 'room_a' is listed in split 'train' and again in 'test'"),
    ("unknown_split", "dataset.json", r"unknown split 'dev'"),
    ("no_splits", "dataset.json", r"'splits' is missing"),
    ("float64_joints", "motions/joints.npy", r"dtype is <f8, expected <f4"),
    ("joints_shape", "motions/joints.npy", r"shape is \(155, 21, 3\), expected \(N, 22, 3\)"),
    ("num_frames", "motions/joints.npy", r"has 155 rows, dataset.json says num_frames = 999"),
    ("face_range", "scenes/room_a/mesh.npz", r"1 faces have vertex indices outside \[0, 60\) \(first: face 0\)"),
    ("face_instance_len", "scenes/room_a/mesh.npz", r"face_instance must be int32 of shape \(86,\) \(one per face\), got int32 \(84,\)"),
    ("face_instance_id", "scenes/room_c/mesh.npz", r"face_instance names instance ids that scene.json does not list: \[42\]"),
    ("vertices_nan", "scenes/room_c/mesh.npz", r"vertices contain NaN or inf \(1 vertices\)"),
    ("mesh_missing_array", "scenes/room_b/mesh.npz", r"missing arrays: faces"),
    ("unknown_action", "motions/sequences.json", r"sequence 'a_walk' annotation 1: unknown action 'fly'"),
    ("bad_target", "motions/sequences.json", r"sequence 'a_step' annotation 0: target 17 is not an object instance id"),
    ("unknown_scene_ref", "motions/sequences.json", r"sequence 'c_walk': scene 'room_z' is not in any split"),
    ("offset_beyond", "motions/sequences.json", r"sequence 'c_walk': frames 150..169 lie beyond motions/joints.npy's 155 rows"),
    ("overlap", "motions/sequences.json", r"sequence 'a_walk' and sequence 'a_step' share rows 50..59"),
    ("bad_fps", "motions/sequences.json", r"sequence 'a_step': fps must be a positive number, got -30"),
    ("dup_seq", "motions/sequences.json", r"sequence 'a_walk': id used twice"),
    ("bad_json", "motions/sequences.json", r"not valid JSON"),
    ("missing_sequences", "motions/sequences.json", r"file is missing"),
    ("scene_split_mismatch", "scenes/room_c/scene.json", r"split is 'val', but dataset.json puts the scene in 'test'"),
    ("scene_id_mismatch", "scenes/room_c/scene.json", r"id is 'room_q', but the folder is 'room_c'"),
    ("bad_color", "scenes/room_a/scene.json", r"object 0: 'color' must be 3 numbers in \[0, 1\]"),
    ("stray_scene", "scenes/room_x", r"scene folder is not listed in any split"),
    ("extra_truncated", "motions/extra/contact.npy", r"truncated: 300 bytes"),
    ("extra_undeclared", "motions/extra/betas.npy", r"not declared in the 'extras' of dataset.json"),
    ("extra_nan", "motions/extra/contact.npy", r"sequence 'c_walk': NaN or inf values in 1 frames \(first: frame 5"),
    ("num_sequences", "dataset.json", r"num_sequences = 5 but motions/sequences.json has 4"),
]


def test_valid_dataset_has_no_problems_and_a_summary(tiny_dataset, capsys):
    assert validate_dataset(tiny_dataset) == []
    assert main(["check-data", tiny_dataset]) == 0
    out = capsys.readouterr().out
    assert "OK" in out
    assert re.search(r"train\s+1\s+2\s+90\s+0\.001", out)
    assert re.search(r"total\s+3\s+4\s+155", out)
    assert re.search(r"walk\s+3\s+0\.1", out) and re.search(r"step_up\s+1", out)
    assert len(out.splitlines()) < 25  # one screen


@pytest.mark.parametrize("how, rel, message", CASES, ids=[f"{c[0]}:{c[1].split('/')[-1]}" for c in CASES])
def test_each_breakage_is_reported_naming_the_file(broken_copy, how, rel, message):
    _break(broken_copy, how)
    problems = validate_dataset(broken_copy)
    want = os.path.join(os.path.abspath(broken_copy), rel)
    hits = [p for p in problems if p.path == want and re.search(message, p.message)]
    assert hits, f"no problem for {rel} matching {message!r}; got:\n" + "\n".join(map(str, problems))


def test_every_problem_is_reported_at_once(broken_copy, capsys):
    for how in ("truncate_joints", "delete_scene", "text_span", "bad_version", "face_range", "bad_target"):
        _break(broken_copy, how)
    problems = validate_dataset(broken_copy)
    files = {os.path.relpath(p.path, broken_copy) for p in problems}
    assert {"motions/joints.npy", "scenes/room_b", "motions/sequences.json", "dataset.json",
            "scenes/room_a/mesh.npz"} <= files
    assert main(["check-data", broken_copy]) == 1
    captured = capsys.readouterr()
    for p in problems:
        assert str(p) in captured.out
    assert f"{len(problems)} problems" in captured.err


def test_check_data_on_a_missing_folder(tmp_path, capsys):
    assert main(["check-data", str(tmp_path / "nope")]) == 1
    assert "no such dataset folder" in capsys.readouterr().out


def test_npz_writer_is_deterministic(tmp_path):
    arrays = {"b": np.arange(6, dtype=np.int32).reshape(2, 3), "a": np.ones(3, np.float32)}
    write_npz(tmp_path / "x.npz", arrays)
    write_npz(tmp_path / "y.npz", dict(reversed(list(arrays.items()))))
    assert (tmp_path / "x.npz").read_bytes() == (tmp_path / "y.npz").read_bytes()
    with zipfile.ZipFile(tmp_path / "x.npz") as zf:
        assert zf.namelist() == ["a.npy", "b.npy"]
    with np.load(tmp_path / "x.npz") as z:
        np.testing.assert_array_equal(z["b"], arrays["b"])


@pytest.mark.parametrize("rel, content", [
    ("dataset.json", "[1, 2]"),
    ("dataset.json", '{"format": "scemos-dataset", "version": "1", "splits": {"train": "room_a"}, "extras": {"x": 3}}'),
    ("motions/sequences.json", '[{"id": 3, "scene_id": null, "fps": "30", "offset": -1, "length": 2.5, "annotations": {}}]'),
    ("motions/sequences.json", '[{"id": "a", "scene_id": "room_a", "fps": 30, "offset": 0, "length": 10, '
                               '"annotations": [{"start": "0", "end": null, "text": 5, "action": [], "target": "x"}, 7]}]'),
    ("scenes/room_a/scene.json", '{"id": "room_a", "split": "train", "objects": [5, {"instance_id": true}], "room": []}'),
    ("scenes/room_a/mesh.npz", "not a zip file"),
    ("motions/joints.npy", "\x93NUMPY garbage"),
])
def test_malformed_files_become_problems_not_crashes(broken_copy, rel, content):
    with open(os.path.join(broken_copy, rel), "w") as f:
        f.write(content)
    problems = validate_dataset(broken_copy)
    assert any(p.path == os.path.join(os.path.abspath(broken_copy), rel) for p in problems), problems
