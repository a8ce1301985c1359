"""TRUMANS import on a tiny folder in the release layout (tests/trumans_fixture.py)."""

from __future__ import annotations

import os
import pickle
import shutil

import numpy as np
import pytest

from scemos_jax.cli import main
from scemos_jax.data import open_dataset, validate_dataset
from scemos_jax.data.importers.action_text import find_target, infer_action
from scemos_jax.data.importers.restricted_unpickle import load_pickled_npy, restricted_loads
from scemos_jax.data.importers.trumans import TrumansOptions, import_trumans, split_of_rank
from scemos_jax.data.importers.trumans_layout import natural_key
from scemos_jax.errors import DataError
from trumans_fixture import write_trumans_release

OPTS = TrumansOptions(min_frames=5, progress=False)


@pytest.fixture(scope="session")
def release(tmp_path_factory):
    root = str(tmp_path_factory.mktemp("trumans") / "src")
    return root, write_trumans_release(root)


@pytest.fixture(scope="session")
def imported(release, tmp_path_factory):
    root, written = release
    out = str(tmp_path_factory.mktemp("trumans_out") / "data")
    summary = import_trumans(root, out, OPTS)
    return out, summary, written


def _copy(release, tmp_path, name="src"):
    dst = str(tmp_path / name)
    shutil.copytree(release[0], dst)
    return dst


def test_import_passes_validation_and_has_expected_counts(imported):
    out, summary, _ = imported
    assert validate_dataset(out) == []
    ds = open_dataset(out)
    # seg0 cut in two by bad frames 40-42, seg1 whole, seg2 cut at frame 50 (piece of 9 frames kept).
    assert sorted(s.id for s in ds.sequences()) == [
        "2023-01-01_10-00-00.0", "2023-01-01_10-00-00.1", "2023-01-01_10-05-00.0",
        "2023-01-02_09-00-00.0", "2023-01-02_09-00-00.1"]
    assert [ds.sequence(i).length for i in ds.sequence_ids()] == [40, 57, 80, 50, 9]
    assert summary["frames"] == 236 and ds.num_frames == 236
    assert all(s.fps == 30.0 for s in ds.sequences())
    assert ds.info["fps"] == 30.0 and ds.info["joints_source"] == "human_joints.npy"


def test_joints_are_the_first_22_of_human_joints_minus_bad_frames(imported):
    out, _, written = imported
    ds = open_dataset(out)
    j = written["joints"]
    np.testing.assert_array_equal(ds.sequence("2023-01-01_10-00-00.0").joints, j[0:40, :22])
    np.testing.assert_array_equal(ds.sequence("2023-01-01_10-00-00.1").joints, j[43:100, :22])
    np.testing.assert_array_equal(ds.sequence("2023-01-02_09-00-00.1").joints, j[231:240, :22])
    np.testing.assert_array_equal(ds.sequence("2023-01-01_10-00-00.1").extra("object_mat"),
                                  written["object_mat"][43:100])


def test_splits_follow_natural_order_of_scene_list(imported):
    ds = open_dataset(imported[0])
    # scene_list = [room10, room2]; natural order room2 < room10 -> room2 train, room10 test.
    assert ds.info["room_splits"] == {"room2": "train", "room10": "test"}
    assert set(ds.splits) == {"train", "test"}
    assert all(s.startswith("room2-") for s in ds.splits["train"]) and ds.splits["test"] == ["room10-p0"]
    assert [split_of_rank(r, 100) for r in (0, 69, 70, 79, 80, 99)] == ["train", "train", "val", "val", "test", "test"]
    assert sorted(["scene_10", "scene_9", "scene_100"], key=natural_key) == ["scene_9", "scene_10", "scene_100"]


def test_texts_are_cut_with_the_sequences_and_get_actions_and_targets(imported):
    ds = open_dataset(imported[0])
    a0 = ds.sequence("2023-01-01_10-00-00.0").annotations
    # Actions lines use inclusive ends: "0 30" covers frames [0, 31); "35 60" is clipped at the cut (frame 40).
    assert [(a.start, a.end, a.action) for a in a0] == [(0, 31, "sit"), (35, 40, "stand_up")]
    a1 = ds.sequence("2023-01-01_10-00-00.1").annotations
    assert [(a.start, a.end, a.text) for a in a1] == [(0, 18, "stand up from the sofa"), (27, 57, "pick up the bottle")]
    scene = ds.scene("room2-p0")
    assert scene.object(a0[0].target).label == "sofa"
    assert ds.scene("room2-p1").object(a1[1].target).label == "bottle"
    lie = ds.sequence("2023-01-02_09-00-00.0").annotations[0]
    assert lie.action == "lie" and ds.scene("room10-p0").object(lie.target).label == "bed"


def test_objects_placed_at_first_frame_and_pose_variants_are_scenes(imported):
    ds = open_dataset(imported[0])
    # seg0 piece 0 (frame 0), piece 1 (frame 43: the chair has moved 0.13 m) and seg1 (chair elsewhere).
    assert ds.splits["train"] == ["room2-p0", "room2-p1", "room2-p2"]
    chair0 = [o for o in ds.scene("room2-p0").objects if o.label == "chair"][0]
    np.testing.assert_allclose([(chair0.bbox_min[i] + chair0.bbox_max[i]) / 2 for i in (0, 2)], [0.5, -1.0], atol=0.05)
    chair2 = [o for o in ds.scene("room2-p2").objects if o.label == "chair"][0]
    assert chair2.bbox_min[0] < -1.5 < chair2.bbox_max[0]
    assert ds.scene("room2-p2").room["object_poses"]["chair_3"][0][3] == pytest.approx(-1.5)
    occ = np.load(os.path.join(imported[0], "scenes", "room2-p0", "occupancy.npz"))
    grid = np.unpackbits(occ["packed"])[: 300 * 100 * 400].reshape(occ["shape"]).astype(bool)
    assert grid[:, 0].all() and not grid[:, 1:].any()


def test_smplx_path_equals_smplx_forward(release, tmp_path):
    from scemos_jax.body.smplx import load_smplx, smplx_forward_jit
    from test_body_smplx import write_random_smplx

    src = _copy(release, tmp_path)
    os.remove(os.path.join(src, "human_joints.npy"))
    model_path = write_random_smplx(str(tmp_path / "SMPLX_NEUTRAL.npz"))
    out = str(tmp_path / "data")
    with pytest.raises(DataError, match="--smplx-model"):
        import_trumans(src, out, OPTS)
    betas = (0.5, -0.3)
    import_trumans(src, out, TrumansOptions(min_frames=5, progress=False, smplx_model=str(tmp_path), betas=betas))
    ds = open_dataset(out)
    assert ds.info["joints_source"] == "smplx" and validate_dataset(out) == []
    _, written = release
    model = load_smplx(model_path, num_betas=10)
    b = np.zeros(10, np.float32)
    b[:2] = betas
    _, ref = smplx_forward_jit(model, betas=b[None], global_orient=written["orient"][43:100],
                           body_pose=written["pose"][43:100], transl=written["transl"][43:100])
    np.testing.assert_allclose(ds.sequence("2023-01-01_10-00-00.1").joints, np.asarray(ref)[:, :22], atol=1e-5)


def test_cli_import_and_check_data(release, tmp_path, capsys):
    out = str(tmp_path / "cli")
    assert main(["import-trumans", release[0], "--out", out, "--min-frames", "10"]) == 0
    assert "4 sequences" in capsys.readouterr().out  # the 9-frame piece is dropped
    assert main(["check-data", out]) == 0
    assert main(["import-trumans", release[0], "--out", out]) == 2  # exists, no --overwrite
    assert "already exists" in capsys.readouterr().err


def test_interrupted_import_resumes_and_leaves_no_dst(release, tmp_path, monkeypatch):
    from scemos_jax.data.importers import trumans

    out = str(tmp_path / "data")
    staged = []
    real = trumans._stage_segment

    def failing(release_, seg, k, *a):
        if k == 2:
            raise KeyboardInterrupt
        staged.append(k)
        return real(release_, seg, k, *a)

    monkeypatch.setattr(trumans, "_stage_segment", failing)
    with pytest.raises(KeyboardInterrupt):
        import_trumans(release[0], out, OPTS)
    assert not os.path.exists(out) and staged == [0, 1]
    staged.clear()
    monkeypatch.setattr(trumans, "_stage_segment", lambda *a: (staged.append(a[2]), real(*a)))
    import_trumans(release[0], out, OPTS)
    assert staged == [2]  # segments 0 and 1 were reused from the staging folder
    assert validate_dataset(out) == [] and not os.path.exists(str(tmp_path / ".data.import-staging"))


def _expect(src, tmp_path, *fragments):
    with pytest.raises(DataError) as info:
        import_trumans(src, str(tmp_path / "out"), OPTS)
    for f in fragments:
        assert f in str(info.value), str(info.value)
    assert not os.path.exists(str(tmp_path / "out"))
    return str(info.value)


def test_missing_files_are_all_listed(release, tmp_path):
    src = _copy(release, tmp_path)
    for name in ("frame_id.npy", "scene_flag.npy"):
        os.remove(os.path.join(src, name))
    shutil.rmtree(os.path.join(src, "Actions"))
    _expect(src, tmp_path, "frame_id.npy: file is missing", "scene_flag.npy: file is missing",
            "Actions: folder is missing", "3 problems")


def test_mismatched_lengths_and_unknown_scene_indices(release, tmp_path):
    src = _copy(release, tmp_path)
    np.save(os.path.join(src, "human_pose.npy"), np.zeros((10, 63), np.float32))
    np.save(os.path.join(src, "frame_id.npy"), np.zeros(239, np.int64))
    _expect(src, tmp_path, "frame_id.npy: 239 rows, but seg_name.npy has 240")
    src2 = _copy(release, tmp_path, "src2")
    flags = np.load(os.path.join(src2, "scene_flag.npy"))
    flags[180:] = 7
    np.save(os.path.join(src2, "scene_flag.npy"), flags)
    _expect(src2, tmp_path, "names scene index 7, but scene_list.npy has 2 scenes")


def test_missing_scene_mesh_and_bad_actions(release, tmp_path):
    src = _copy(release, tmp_path)
    os.remove(os.path.join(src, "Scene_mesh", "room10.obj"))
    _expect(src, tmp_path, "room10.obj: scene mesh is missing")
    src2 = _copy(release, tmp_path, "src2")
    with open(os.path.join(src2, "Actions", "2023-01-01@10-05-00.txt"), "a") as f:
        f.write("10\t500\ttoo long\nnot a line\n")
    _expect(src2, tmp_path, "frames 10..500 run past the segment's 80 frames", "expected 'start<TAB>end<TAB>text'")


def test_malicious_object_pose_pickle_is_refused_and_runs_nothing(release, tmp_path):
    src = _copy(release, tmp_path)
    flag = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {flag}",))

    path = os.path.join(src, "Object_all", "Object_pose", "2023-01-01@10-05-00.npy")
    np.save(path, np.array({"chair_3": Evil()}, dtype=object), allow_pickle=True)
    _expect(src, tmp_path, "refuses global", "system", "2023-01-01@10-05-00.npy")
    assert not flag.exists()
    with pytest.raises(DataError, match="refuses global builtins.eval"):
        restricted_loads(pickle.dumps(_EvalCall()), "x")
    assert not flag.exists()


class _EvalCall:
    def __reduce__(self):
        return (eval, ("1+1",))


def test_restricted_unpickler_reads_plain_containers(tmp_path):
    value = {"a": {"location": np.arange(6.0).reshape(2, 3), "rotation": [0.1, 2]}, "b": ("x", 3, None)}
    path = str(tmp_path / "p.npy")
    np.save(path, np.array(value, dtype=object), allow_pickle=True)
    got = load_pickled_npy(path)
    np.testing.assert_array_equal(got["a"]["location"], value["a"]["location"])
    assert got["b"] == ("x", 3, None) and got["a"]["rotation"] == [0.1, 2]


def test_action_rule_and_target_rule():
    assert infer_action("Walk to the sofa and sit down") == "sit"
    assert infer_action("get up from the bed") == "get_up"
    assert infer_action("stand up") == "stand_up"
    assert infer_action("step onto the platform") == "step_up"
    assert infer_action("step down from the platform") == "step_down"
    assert infer_action("pick up the cup") == "idle"
    from scemos_jax.data.types import SceneObject

    objs = [SceneObject(i, lab, lab, (0.5, 0.5, 0.5), (x, 0, 0), (x + 1, 1, 1)) for i, (lab, x) in
            enumerate([("chair", 0.0), ("chair", 5.0), ("table", 2.0)])]
    assert find_target("sit on the chair next to the table", objs, np.array([5.2, 0, 0.5])) == 1
    assert find_target("walk to the table and the chairs", objs) == 2
    assert find_target("turn around", objs) is None
