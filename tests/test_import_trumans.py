"""TRUMANS import on a tiny folder in the release layout (tests/trumans_fixture.py)."""

from __future__ import annotations

import dataclasses
import os
import pickle
import shutil

import numpy as np
import pytest

from scemos_jax.cli import main
from scemos_jax.dataset import open_dataset, validate_dataset
from scemos_jax.sources.importers.action_text import find_target, infer_action
from scemos_jax.sources.importers.restricted_unpickle import load_pickled_npy, restricted_loads
from scemos_jax.sources.importers.trumans import TrumansOptions, check_trumans, import_trumans
from scemos_jax.sources.importers.trumans_layout import natural_key
from scemos_jax.sources.importers.trumans_scene import row_to_column
from scemos_jax.sources.importers.trumans_split import room_splits, split_of_rank
from scemos_jax.errors import DataError
from trumans_fixture import (
    AUGMENT_OK, BED, GAP_SEGMENT, LIVING, OBJECT_MESHES, SCENE_LIST, SPARE_A, SPARE_B, augment_matrix,
    write_trumans_release,
)

OPTS = TrumansOptions(min_frames=5, progress=False, frame_index="frame_id")
SEG0, SEG1, SEG2 = "2023-01-01_10-00-00", "2023-01-01_10-05-00", "2023-01-02_09-00-00"
GAP = "2023-01-03_08-00-00"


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


def _report(out):
    return open_dataset(out).info["import_report"]


def _objects(ds, scene_id):
    return {o.name.replace(" ", "_"): o for o in ds.scene(scene_id).objects}


def test_import_passes_validation_and_has_expected_counts(imported):
    out, summary, _ = imported
    assert validate_dataset(out) == []
    ds = open_dataset(out)
    # seg0 cut in two by bad frames 40-42, seg1 whole, seg2 cut at frame 50 (piece of 9 frames kept),
    # the gap segment cut where frame_id jumps from 29 to 40; augmented clips skipped by default.
    assert ds.sequence_ids() == [f"{SEG0}.0", f"{SEG0}.1", f"{SEG1}.0", f"{SEG2}.0", f"{SEG2}.1", f"{GAP}.0", f"{GAP}.1"]
    assert [ds.sequence(i).length for i in ds.sequence_ids()] == [40, 57, 80, 50, 9, 30, 30]
    assert summary["frames"] == 296 and ds.num_frames == 296
    assert all(s.fps == 30.0 for s in ds.sequences())
    assert ds.info["fps"] == 30.0 and ds.info["joints_source"] == "human_joints.npy"


def test_joints_are_the_first_22_of_human_joints_minus_bad_frames(imported):
    out, _, written = imported
    ds = open_dataset(out)
    j = written["joints"]
    np.testing.assert_array_equal(ds.sequence(f"{SEG0}.0").joints, j[0:40, :22])
    np.testing.assert_array_equal(ds.sequence(f"{SEG0}.1").joints, j[43:100, :22])
    np.testing.assert_array_equal(ds.sequence(f"{SEG2}.1").joints, j[231:240, :22])
    np.testing.assert_array_equal(ds.sequence(f"{SEG0}.1").extra("object_mat"), written["object_mat"][43:100])


def test_split_ranks_only_referenced_rooms_by_the_released_rule(release, imported):
    assert not os.path.exists(os.path.join(release[0], "Scene_mesh", f"{SPARE_B}.obj"))
    ds = open_dataset(imported[0])
    # scene_list = [BED, LIVING, SPARE_A, SPARE_B]; the spare rooms sort first but no frame uses them
    # (SPARE_B has no mesh, and none is needed). Among the 2 used rooms: int(0.7 * 2) = 1 train.
    assert ds.info["room_splits"] == {LIVING: "train", BED: "test"}
    assert ds.info["split"] == "released"
    assert _report(imported[0])["scenes"]["unreferenced"] == [SPARE_A, SPARE_B]
    assert ds.splits["test"] == [f"{BED}-p0"] and all(s.startswith(LIVING) for s in ds.splits["train"])
    # Counting the unreferenced rooms would have put both used rooms in test.
    assert room_splits(SCENE_LIST) == {SPARE_A: "train", SPARE_B: "train", LIVING: "test", BED: "test"}
    assert [split_of_rank(r, 100) for r in (0, 69, 70, 99)] == ["train", "train", "test", "test"]
    assert [split_of_rank(r, 100, "70-10-20") for r in (0, 69, 70, 79, 80, 99)] == \
        ["train", "train", "val", "val", "test", "test"]
    assert sorted(["scene_10", "scene_9", "scene_100"], key=natural_key) == ["scene_9", "scene_10", "scene_100"]
    assert sorted([BED, LIVING], key=natural_key) == [LIVING, BED]  # 9d1c... < 10ab...


def test_texts_are_cut_with_the_sequences_and_get_actions_and_targets(imported):
    ds = open_dataset(imported[0])
    a0 = ds.sequence(f"{SEG0}.0").annotations
    # Actions lines use inclusive ends: "0 30" covers frames [0, 31); "35 60" is clipped at the cut (frame 40).
    assert [(a.start, a.end, a.action) for a in a0] == [(0, 31, "sit"), (35, 40, "stand_up")]
    a1 = ds.sequence(f"{SEG0}.1").annotations
    assert [(a.start, a.end, a.text) for a in a1] == [(0, 18, "stand up from the sofa"), (27, 57, "pick up the bottle")]
    assert ds.scene(f"{LIVING}-p0").object(a0[0].target).label == "sofa"
    assert ds.scene(f"{LIVING}-p1").object(a1[1].target).label == "bottle"
    lie = ds.sequence(f"{SEG2}.0").annotations[0]
    assert lie.action == "lie" and ds.scene(f"{BED}-p0").object(lie.target).label == "bed"


def test_objects_placed_at_first_frame_and_pose_variants_are_scenes(imported):
    ds = open_dataset(imported[0])
    # seg0 piece 0 (frame 0), piece 1 (frame 43: the chair has moved 0.13 m), seg1 (chair elsewhere), gap pieces.
    assert ds.splits["train"] == [f"{LIVING}-p{k}" for k in range(5)]
    chair0 = _objects(ds, f"{LIVING}-p0")["chair"]
    np.testing.assert_allclose([(chair0.bbox_min[i] + chair0.bbox_max[i]) / 2 for i in (0, 2)], [0.5, -1.0], atol=0.05)
    chair2 = _objects(ds, f"{LIVING}-p2")["chair"]
    assert chair2.bbox_min[0] < -1.5 < chair2.bbox_max[0]
    assert ds.scene(f"{LIVING}-p2").room["object_poses"]["chair_3"][0][3] == pytest.approx(-1.5)
    occ = np.load(os.path.join(imported[0], "scenes", f"{LIVING}-p0", "occupancy.npz"))
    grid = np.unpackbits(occ["packed"])[: 300 * 100 * 400].reshape(occ["shape"]).astype(bool)
    assert grid[:, 0].all() and not grid[:, 1:].any()


def test_partial_object_tracks_and_long_actions_warn_and_are_counted_by_segment(imported):
    out = imported[0]
    ds = open_dataset(out)
    report = _report(out)
    # bottle's track is 20 frames long, lamp is NaN before frame 35, vase_9 has no mesh; "50 80" runs past frame 69.
    assert report["by_segment"] == {GAP_SEGMENT: {"actions_clipped": 1, "object_mesh_missing": 1,
                                                  "object_pose_nan": 1, "object_pose_short": 1}}
    first = ds.scene(ds.sequence(f"{GAP}.0").scene_id).room["object_poses"]
    second = ds.scene(ds.sequence(f"{GAP}.1").scene_id).room["object_poses"]
    assert sorted(first) == ["bottle", "office_chair"]          # frame 0: lamp is NaN there
    assert sorted(second) == ["lamp", "office_chair"]           # frame 40: past the bottle's track
    # Under frame_id: "50 80" -> [50, 70), counted from the piece's first frame (40).
    assert [(a.start, a.end) for a in ds.sequence(f"{GAP}.1").annotations] == [(0, 6), (10, 30)]


def test_frame_id_that_is_not_0_to_n_is_an_explicit_choice(release, tmp_path):
    with pytest.raises(DataError, match=r"1 segments have a frame_id that is not 0\.\.n-1.*--frame-index"):
        import_trumans(release[0], str(tmp_path / "refused"), TrumansOptions(min_frames=5, progress=False))
    assert not os.path.exists(tmp_path / "refused")
    check = check_trumans(release[0], TrumansOptions(min_frames=5, progress=False))
    assert check["import_report"]["frame_id"]["examples"] == [GAP_SEGMENT]
    out = str(tmp_path / "rows")
    import_trumans(release[0], out, TrumansOptions(min_frames=5, progress=False, frame_index="row"))
    ds = open_dataset(out)
    # By row offset: one piece of 60 rows; "21 45" stays [21, 46), "50 80" is clipped to the 60 rows.
    assert ds.sequence(f"{GAP}.0").length == 60 and f"{GAP}.1" not in ds.sequence_ids()
    assert [(a.start, a.end) for a in ds.sequence(f"{GAP}.0").annotations] == [(0, 21), (21, 46), (50, 60)]
    assert ds.info["frame_index"] == "row"


def test_augmented_clips_skipped_by_default_and_counted(imported):
    aug = _report(imported[0])["augmented"]
    assert aug["clips"] == 3 and aug["frames"] == 190 and aug["imported"] == 0
    assert aug["skipped"]["not requested (--augmented)"]["clips"] == 3
    assert not any("augment" in i for i in open_dataset(imported[0]).sequence_ids())


def test_augmented_opt_in_takes_base_actions_and_object_mat_objects(release, tmp_path):
    out = str(tmp_path / "aug")
    import_trumans(release[0], out, TrumansOptions(min_frames=5, progress=False, frame_index="frame_id", augmented=True))
    ds = open_dataset(out)
    aug = ds.info["import_report"]["augmented"]
    assert aug["imported"] == 1
    assert aug["skipped"]["frames differ from the base recording"]["examples"] == ["2023-01-01@10-05-00_augment2"]
    assert aug["skipped"]["no base recording"]["examples"] == ["2023-01-05@12-00-00_augment1"]
    seq = ds.sequence(f"{SEG1}_augment1.0")
    assert [(a.start, a.end, a.text) for a in seq.annotations] == [(0, 80, "walk to the chair")]  # the base's
    assert ds.info["sequences"][seq.id] == {"segment": AUGMENT_OK, "first_frame": 0, "augment_of": "2023-01-01@10-05-00"}
    scene = ds.scene(seq.scene_id)
    # Only what object_flag/object_mat place (never the base's Object_pose chair_3 and bottle).
    assert list(scene.room["object_poses"]) == ["office_chair"]
    lo, hi = (np.asarray(c, np.float64) for c in OBJECT_MESHES["office_chair"])
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    m = augment_matrix()
    chair = _objects(ds, seq.scene_id)["office_chair"]
    want = corners @ m[:3, :3] + m[:3, 3]          # the release's row-vector convention
    np.testing.assert_allclose([chair.bbox_min, chair.bbox_max], [want.min(0), want.max(0)], atol=1e-5)
    wrong = corners @ m[:3, :3].T + m[:3, 3]       # column vectors would land elsewhere
    assert np.abs(wrong.min(0) - want.min(0)).max() > 0.1


def test_object_mat_is_applied_to_row_vectors():
    m = augment_matrix()
    v = np.array([[0.55, 0.1, 0.2], [1.0, 0.0, 0.0]])
    c = row_to_column(m)
    np.testing.assert_allclose((c @ np.c_[v, np.ones(2)].T).T[:, :3], v @ m[:3, :3] + m[:3, 3], atol=1e-6)


def test_only_one_object_array_and_object_mat_001_name(release, tmp_path):
    src = _copy(release, tmp_path)
    os.rename(os.path.join(src, "object_mat.npy"), os.path.join(src, "object_mat-001.npy"))
    out = str(tmp_path / "renamed")
    import_trumans(src, out, OPTS)
    ds = open_dataset(out)
    assert "object_mat" in ds.extra_names
    np.testing.assert_array_equal(ds.sequence(f"{SEG1}.0").extra("object_mat"), release[1]["object_mat"][100:180])
    assert ds.info["import_report"]["notes"][0] == "object_mat.npy read from object_mat-001.npy"
    os.remove(os.path.join(src, "object_flag.npy"))
    out = str(tmp_path / "half")
    import_trumans(src, out, OPTS)
    ds = open_dataset(out)
    assert ds.extra_names == [] and validate_dataset(out) == []
    assert "only object_mat-001.npy is present" in ds.info["import_report"]["notes"][0]


def test_bad_frames_are_global_row_indices_and_a_mask_is_refused(release, tmp_path):
    src = _copy(release, tmp_path)
    mask = np.zeros(490, bool)
    mask[[40, 41, 42]] = True
    np.save(os.path.join(src, "bad_frames.npy"), mask)
    _expect(src, tmp_path, "bad_frames.npy: dtype bool, expected integer global row indices")


def test_smplx_path_equals_smplx_forward_with_male_default_and_betas_npy(release, tmp_path):
    from scemos_jax.body.smplx import load_smplx, smplx_forward_jit
    from test_body_smplx import write_random_smplx

    src = _copy(release, tmp_path)
    os.remove(os.path.join(src, "human_joints.npy"))
    os.makedirs(tmp_path / "models")
    model_path = write_random_smplx(str(tmp_path / "models" / "SMPLX_MALE.npz"))  # --gender male is the default
    out = str(tmp_path / "data")
    with pytest.raises(DataError, match="--smplx-model"):
        import_trumans(src, out, OPTS)
    betas = np.random.default_rng(1).normal(size=(490, 10)).astype(np.float32)  # one shape per frame
    np.save(os.path.join(src, "betas.npy"), betas)
    import_trumans(src, out, TrumansOptions(min_frames=5, progress=False, frame_index="frame_id",
                                            smplx_model=str(tmp_path / "models")))
    ds = open_dataset(out)
    assert ds.info["joints_source"] == "smplx" and ds.info["gender"] == "male" and validate_dataset(out) == []
    assert ds.info["betas"] == "betas.npy (per frame)"
    _, written = release
    model = load_smplx(model_path, num_betas=10)
    _, ref = smplx_forward_jit(model, betas=betas[43:100], global_orient=written["orient"][43:100],
                               body_pose=written["pose"][43:100], transl=written["transl"][43:100])
    np.testing.assert_allclose(ds.sequence(f"{SEG0}.1").joints, np.asarray(ref)[:, :22], atol=1e-5)


def test_smplx_fit_to_human_joints_is_reported(release, tmp_path):
    from scemos_jax.sources.importers.body_joints import SmplxJoints
    from test_body_smplx import write_random_smplx

    src = _copy(release, tmp_path)
    model_path = write_random_smplx(str(tmp_path / "SMPLX_MALE.npz"))
    opts = TrumansOptions(min_frames=5, progress=False, frame_index="frame_id", smplx_model=model_path)
    without = check_trumans(src, dataclasses.replace(opts, smplx_model=None))["import_report"]
    assert "smplx_fit" not in without and "pass --smplx-model to check that they agree" in without["notes"][0]
    fit = check_trumans(src, opts)["import_report"]["smplx_fit"]
    assert not fit["under_1mm"] and fit["max_m"] > 0.01         # the fixture's joints are not SMPL-X
    w = release[1]
    posed = SmplxJoints(model_path)(w["orient"], w["pose"], w["transl"])
    np.save(os.path.join(src, "human_joints.npy"), np.concatenate([posed, posed[:, :2] + 0.1], axis=1))
    check = check_trumans(src, opts)
    fit = check["import_report"]["smplx_fit"]
    assert fit["under_1mm"] and fit["max_m"] < 1e-5 and fit["frames"] == 296
    assert any("NOT" not in line and "1 mm" in line for line in check["report"])


def test_cli_import_check_and_check_data(release, tmp_path, capsys):
    out = str(tmp_path / "cli")
    assert main(["import-trumans", release[0], "--out", out, "--min-frames", "10"]) == 2
    assert "--frame-index" in capsys.readouterr().err
    assert main(["import-trumans", release[0], "--check"]) == 0
    captured = capsys.readouterr()
    assert "augmented clips: 3 (190 frames), 0 imported" in captured.err and not os.path.exists(out)
    assert main(["import-trumans", release[0], "--out", out, "--min-frames", "10", "--frame-index", "frame_id"]) == 0
    assert "6 sequences" in capsys.readouterr().out  # the 9-frame piece is dropped
    assert main(["check-data", out]) == 0
    assert main(["import-trumans", release[0], "--out", out, "--frame-index", "frame_id"]) == 2  # exists
    assert "already exists" in capsys.readouterr().err


def test_preview_puts_the_sitting_pelvis_on_the_chair_placed_from_object_pose(release, tmp_path, capsys):
    prev = tmp_path / "prev"
    assert main(["import-trumans", release[0], "--check", "--frame-index", "frame_id", "--preview", str(prev),
                 "--preview-count", "2", "--min-frames", "5"]) == 0
    lines = capsys.readouterr().out.splitlines()
    gap = [line for line in lines if f"{GAP_SEGMENT}.png" in line]
    assert gap and "frame 45 (end of the first sit action): pelvis inside the footprint of office_chair" in gap[0]
    png = (prev / f"{GAP_SEGMENT}.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert sorted(os.listdir(prev)) == sorted(["2023-01-01@10-00-00.png", f"{GAP_SEGMENT}.png"])
    # A wrong sign of the yaw (another Euler convention) would not put the chair under the pelvis.
    src = _copy(release, tmp_path)
    path = os.path.join(src, "Object_all", "Object_pose", f"{GAP_SEGMENT}.npy")
    poses = load_pickled_npy(path)
    poses["office_chair"]["rotation"] = -poses["office_chair"]["rotation"]
    np.save(path, np.array(poses, dtype=object), allow_pickle=True)
    assert main(["import-trumans", src, "--check", "--frame-index", "frame_id", "--preview", str(tmp_path / "p2"),
                 "--preview-count", "2", "--min-frames", "5"]) == 0
    assert "pelvis NOT inside any placed object" in [ln for ln in capsys.readouterr().out.splitlines() if GAP_SEGMENT in ln][0]


def test_interrupted_import_resumes_and_leaves_no_dst(release, tmp_path, monkeypatch):
    from scemos_jax.sources.importers import trumans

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
    assert staged == [2, 3]  # segments 0 and 1 were reused from the staging folder
    assert validate_dataset(out) == [] and not os.path.exists(str(tmp_path / ".data.import-staging"))
    # The decisions staged before the interruption are still counted.
    assert _report(out)["by_segment"][GAP_SEGMENT]["object_pose_short"] == 1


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
    np.save(os.path.join(src, "frame_id.npy"), np.zeros(489, np.int64))
    _expect(src, tmp_path, "frame_id.npy: 489 rows, but seg_name.npy has 490", "human_pose.npy: 10 rows")
    src2 = _copy(release, tmp_path, "src2")
    flags = np.load(os.path.join(src2, "scene_flag.npy"))
    flags[180:240] = 7
    np.save(os.path.join(src2, "scene_flag.npy"), flags)
    _expect(src2, tmp_path, "names scene index 7, but scene_list.npy has 4 scenes")


def test_missing_mesh_of_a_used_room_and_unreadable_actions_are_refused(release, tmp_path):
    src = _copy(release, tmp_path)
    os.remove(os.path.join(src, "Scene_mesh", f"{BED}.obj"))
    _expect(src, tmp_path, f"{BED}.obj: scene mesh is missing")
    src2 = _copy(release, tmp_path, "src2")
    with open(os.path.join(src2, "Actions", "2023-01-01@10-05-00.txt"), "a") as f:
        f.write("not a line\n")
    _expect(src2, tmp_path, "expected 'start<TAB>end<TAB>text'")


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
    from scemos_jax.dataset.types import SceneObject

    objs = [SceneObject(i, lab, lab, (0.5, 0.5, 0.5), (x, 0, 0), (x + 1, 1, 1)) for i, (lab, x) in
            enumerate([("chair", 0.0), ("chair", 5.0), ("table", 2.0)])]
    assert find_target("sit on the chair next to the table", objs, np.array([5.2, 0, 0.5])) == 1
    assert find_target("walk to the table and the chairs", objs) == 2
    assert find_target("turn around", objs) is None
