"""`scemos import-joints`: a folder of your own world joints into the dataset format and back."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from scemos_jax.cli import main
from scemos_jax.dataset import open_dataset, validate_dataset
from scemos_jax.sources.importers.joints_folder import import_joints
from scemos_jax.errors import DataError
from trumans_fixture import write_obj


def _walk(t, seed):
    rng = np.random.default_rng(seed)
    rest = rng.normal(size=(22, 3)) * 0.2
    rest[:, 1] = np.linspace(0.0, 0.8, 22)
    rest[0] = 0
    rest[15, 1] = 0.7  # head above the pelvis
    root = np.stack([np.linspace(0, 2, t), np.full(t, 0.9), np.zeros(t)], 1)
    return (root[:, None] + rest[None]).astype(np.float32)


def write_joints_folder(root, shared_scene=False):
    os.makedirs(os.path.join(root, "joints"), exist_ok=True)
    os.makedirs(os.path.join(root, "scenes"), exist_ok=True)
    np.save(os.path.join(root, "joints", "walk_a.npy"), _walk(40, 0))
    np.save(os.path.join(root, "joints", "walk_b.npy"), _walk(61, 1))
    floor = [("floor", ((-3, -0.02, -3), (3, 0, 3)))]
    write_obj(os.path.join(root, "scenes", "kitchen.obj"), floor + [("table", ((0, 0, 0), (1, 0.7, 1)))])
    write_obj(os.path.join(root, "scene.obj"), floor)
    with open(os.path.join(root, "meta.json"), "w") as f:
        json.dump({"fps": 20, "sequences": {"walk_b": {"fps": 30, "scene": "kitchen"}},
                   "scene_splits": {"kitchen": "test"}}, f)
    with open(os.path.join(root, "annotations.tsv"), "w") as f:
        f.write("# sequence\tstart\tend\ttext[\taction]\n")
        f.write("walk_a\t0\t40\twalk forward\n")
        f.write("walk_b\t0\t30\twalk to the table\n")
        f.write("walk_b\t30\t61\tstand still\tidle\n")
    return root


@pytest.fixture(scope="session")
def folder(tmp_path_factory):
    return write_joints_folder(str(tmp_path_factory.mktemp("joints") / "src"))


def test_round_trip_keeps_joints_fps_texts_and_splits(folder, tmp_path):
    out = str(tmp_path / "data")
    summary = import_joints(folder, out, progress=False)
    assert summary["sequences"] == 2 and validate_dataset(out) == []
    ds = open_dataset(out)
    a, b = ds.sequence("walk_a"), ds.sequence("walk_b")
    np.testing.assert_array_equal(a.joints, np.load(os.path.join(folder, "joints", "walk_a.npy")))
    np.testing.assert_array_equal(b.joints, np.load(os.path.join(folder, "joints", "walk_b.npy")))
    assert (a.fps, b.fps) == (20.0, 30.0) and (a.scene_id, b.scene_id) == ("scene", "kitchen")
    assert ds.splits == {"train": ["scene"], "test": ["kitchen"]}
    assert [(x.start, x.end, x.action) for x in b.annotations] == [(0, 30, "walk"), (30, 61, "idle")]


def test_resample_to_a_common_rate(folder, tmp_path):
    out = str(tmp_path / "data10")
    assert main(["import-joints", folder, "--out", out, "--fps", "10"]) == 0
    ds = open_dataset(out)
    b = ds.sequence("walk_b")
    src = np.load(os.path.join(folder, "joints", "walk_b.npy"))
    assert b.fps == 10.0 and b.length == 21
    np.testing.assert_allclose(b.joints, src[::3])
    assert [(x.start, x.end) for x in b.annotations] == [(0, 10), (10, 21)]
    assert ds.sequence("walk_a").length == 20


def test_broken_folder_lists_every_problem(folder, tmp_path):
    import shutil

    src = str(tmp_path / "bad")
    shutil.copytree(folder, src)
    np.save(os.path.join(src, "joints", "flat.npy"), np.zeros((5, 24, 3), np.float32))
    nan = _walk(10, 2)
    nan[3, 0, 0] = np.nan
    np.save(os.path.join(src, "joints", "nan.npy"), nan)
    with open(os.path.join(src, "annotations.tsv"), "a") as f:
        f.write("walk_a\t30\t90\ttoo long\nghost\t0\t1\tno joints\n")
    with pytest.raises(DataError) as info:
        import_joints(src, str(tmp_path / "out"), progress=False)
    msg = str(info.value)
    for fragment in ("flat.npy: shape (5, 24, 3)", "nan.npy: NaN or inf in 1 frames (first: 3)",
                     "frames [30, 90) are not inside sequence 'walk_a' of 40 frames",
                     "sequence 'ghost' has no joints/ghost.npy", "4 problems"):
        assert fragment in msg, msg
    assert not os.path.exists(str(tmp_path / "out"))
    assert main(["import-joints", src, "--out", str(tmp_path / "out")]) == 2
