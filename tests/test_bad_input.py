"""Bad input is refused before the work, in one line that names the file and the field."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

from conftest import box_scene, walking_joints
from random_motions import random_motion
from scemos_jax import configs
from scemos_jax.cli import main
from scemos_jax.dataset import Annotation, DatasetWriter, open_dataset, validate_dataset
from scemos_jax.sources.importers.joint_plausibility import implausible
from scemos_jax.sources.importers.joints_folder import import_joints
from scemos_jax.features.prepare import prepare
from scemos_jax.dataset.validate import require_valid_dataset
from scemos_jax.errors import DataError, ScemosError
from trumans_fixture import write_obj


def _one_line_error(capsys, command: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert err and "Traceback" not in "\n".join(err), err
    last = err[-1]
    assert last.startswith(f"scemos {command}: error: "), err
    return last


# ------------------------------------------------------------------------------- config values


@pytest.mark.parametrize("spec, override, field", [
    ("tokenizer:tiny", "batch_size=0", "config.batch_size = 0"),
    ("tokenizer:tiny", "batch_size=-4", "config.batch_size = -4"),
    ("tokenizer:tiny", "data.window=0", "config.data.window = 0"),
    ("tokenizer:tiny", "data.window_stride=-1", "config.data.window_stride = -1"),
    ("tokenizer:tiny", "total_steps=0", "config.total_steps = 0"),
    ("tokenizer:tiny", "keep_checkpoints=-1", "config.keep_checkpoints = -1"),
    ("scemos:tiny", "planner.batch_size=0", "config.planner.batch_size = 0"),
    ("scemos:tiny", "generate.batch=0", "config.generate.batch = 0"),
])
def test_config_values_that_cannot_run_are_refused_when_loaded(spec, override, field):
    with pytest.raises(ScemosError, match=f"^{field}: must be "):
        configs.load_config(f"experiments/{spec.replace(':', '.py:')}", [f"--config.{override}"])


def test_train_with_a_bad_batch_size_fails_before_touching_the_workdir(tiny_dataset, tmp_path, capsys):
    workdir = tmp_path / "w"
    assert main(["train", "--config", "experiments/tokenizer.py:tiny", "--workdir", str(workdir),
                 f"--config.data.root={tiny_dataset}", "--config.batch_size=-4"]) == 2
    assert "config.batch_size = -4" in _one_line_error(capsys, "train")
    assert not workdir.exists()


# ------------------------------------------------------------------- datasets check-data rejects

BREAKAGES = {
    "start after end": ({"start": 30, "end": 10}, "text span [30, 10) is out of range"),
    "end past the sequence": ({"end": 61}, "text span [0, 61) is out of range"),
    "negative start": ({"start": -2}, "text span [-2, 40) is out of range"),
    "empty text": ({"text": "  "}, "'text' must be a non-empty string"),
}


def _break_annotation(root: str, change: dict) -> None:
    path = os.path.join(root, "motions", "sequences.json")
    with open(path) as f:
        records = json.load(f)
    records[0]["annotations"][0].update(change)  # a_walk, 60 frames, annotation [0, 40)
    with open(path, "w") as f:
        json.dump(records, f)


@pytest.mark.parametrize("breakage", sorted(BREAKAGES))
def test_every_command_that_reads_a_dataset_refuses_what_check_data_rejects(breakage, broken_copy, tmp_path, capsys):
    change, message = BREAKAGES[breakage]
    _break_annotation(broken_copy, change)
    assert any(message in str(p) for p in validate_dataset(broken_copy))
    where = "sequences.json: sequence 'a_walk' annotation 0: " + message
    root = f"--config.data.root={broken_copy}"
    for command, argv in (("prepare", ["prepare", "--config", "experiments/tokenizer.py:tiny", root]),
                          ("train", ["train", "--config", "experiments/tokenizer.py:tiny", "--workdir",
                                     str(tmp_path / "train"), root]),
                          ("pipeline", ["pipeline", "--config", "experiments/scemos.py:tiny", "--workdir",
                                        str(tmp_path / "pipe"), root])):
        assert main(argv) == 2, command
        assert where in _one_line_error(capsys, command)
    assert not os.path.exists(os.path.join(broken_copy, "cache"))  # no stage did any work
    assert not (tmp_path / "train").exists() and not (tmp_path / "pipe").exists()


def test_nan_joints_are_named_by_file_sequence_and_capture_frame(broken_copy):
    ds = open_dataset(broken_copy)
    seq = ds.sequence("a_walk")
    joints = np.load(os.path.join(broken_copy, "motions", "joints.npy"), mmap_mode="r+")
    joints[seq.offset + 31, 5, 1] = np.nan  # frame 31 at 30 fps; frame 10 after resampling to 10 fps
    joints.flush()
    del joints
    config = configs.load_config("experiments/tokenizer.py:tiny", [f"--config.data.root={broken_copy}"])
    with pytest.raises(DataError) as info:
        prepare(config, workers=1, progress=False, log=lambda line: None)
    msg = str(info.value)
    assert "motions/joints.npy: sequence 'a_walk': NaN or inf values in 1 frames" in msg, msg
    assert "first: frame 31 of the sequence" in msg and "frame index" not in msg, msg


# ------------------------------------------------------------------------- too short, found early


def test_a_one_frame_sequence_is_refused_by_the_first_command(tmp_path):
    mesh, objects, room = box_scene()
    with pytest.raises(DataError, match=r"T >= 2"):
        with DatasetWriter(str(tmp_path / "w"), name="x", source="test") as w:
            w.add_scene("room", mesh, objects, "train", room=room)
            w.add_sequence("one", "room", walking_joints((1, 1), (2, 2), 1), 30.0, [])
    src = tmp_path / "src"
    (src / "joints").mkdir(parents=True)
    np.save(src / "joints" / "one.npy", walking_joints((1, 1), (2, 2), 1))
    write_obj(str(src / "scene.obj"), [("floor", ((-3, -0.02, -3), (3, 0, 3)))])
    with pytest.raises(DataError, match=r"one\.npy: shape \(1, 22, 3\), expected \(T, 22, 3\) with T >= 2"):
        import_joints(str(src), str(tmp_path / "out"), progress=False)


def test_check_data_refuses_a_one_frame_record(broken_copy):
    path = os.path.join(broken_copy, "motions", "sequences.json")
    with open(path) as f:
        records = json.load(f)
    records[-1]["length"] = 1  # c_walk
    with open(path, "w") as f:
        json.dump(records, f)
    assert any("sequence 'c_walk': offset/length must be integers >= 0 / >= 2" in str(p)
               for p in validate_dataset(broken_copy))


def test_a_sequence_too_short_for_the_model_rate_is_found_before_prepare(tmp_path):
    mesh, objects, room = box_scene()
    root = str(tmp_path / "short")
    with DatasetWriter(root, name="short", source="test") as w:
        w.add_scene("room", mesh, objects, "train", room=room)
        w.add_sequence("long", "room", walking_joints((1, 1), (3, 2), 60), 30.0, [Annotation(0, 60, "walk", "walk")])
        w.add_sequence("blip", "room", walking_joints((1, 1), (1.1, 1), 2), 30.0, [Annotation(0, 2, "walk", "walk")])
    assert validate_dataset(root) == []  # a valid dataset ...
    require_valid_dataset(root, 30.0)
    with pytest.raises(DataError, match=r"sequence 'blip': 2 frames at 30 fps give fewer than 2 frames at the "
                                        r"model rate of 10 fps"):
        require_valid_dataset(root, 10.0)  # ... that the 10 fps models cannot use


# -------------------------------------------------------------------------- generate's start spot


def _box_mesh():
    import trimesh

    mesh, _, _ = box_scene()
    return trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)


@pytest.mark.parametrize("xz, why", [((10.0, 10.0), "outside the room"), ((-0.05, 2.0), "in or against a wall"),
                                      ((1.5, 3.4), "in or against a wall or an object")])
def test_a_start_where_no_body_fits_moves_to_the_nearest_free_spot(xz, why):
    from scemos_jax.generate.start import place_start

    mesh = _box_mesh()
    spot, message = place_start(mesh, xz)
    assert message is not None and why in message and f"--start {xz[0]:g},{xz[1]:g}" in message, message
    assert place_start(mesh, spot)[1] is None  # the new spot is free
    free, _ = place_start(mesh, (2.5, 1.0))
    np.testing.assert_array_equal(free, [2.5, 1.0])  # a free start is kept as asked


def test_a_start_inside_a_dataset_object_names_it(tiny_dataset):
    from scemos_jax.generate.start import place_start

    scene = open_dataset(tiny_dataset).scene("room_a")
    spot, message = place_start(scene, (1.5, 3.4))
    assert "inside the blue sofa" in message, message
    assert not (0.5 <= spot[0] <= 2.5 and 3.0 <= spot[1] <= 3.9)


# ------------------------------------------------------------------------- implausible own motion


def _joints_folder(root, joints, annotations: bytes = b"walk\t0\t40\twalk forward\n", meta=None):
    (root / "joints").mkdir(parents=True)
    np.save(root / "joints" / "walk.npy", np.asarray(joints, np.float32))
    write_obj(str(root / "scene.obj"), [("floor", ((-3, -0.02, -3), (3, 0, 3)))])
    (root / "annotations.tsv").write_bytes(annotations)
    if meta is not None:
        (root / "meta.json").write_text(meta)
    return str(root)


WALK = walking_joints((0.5, 0.5), (2.0, 1.5), 60)


@pytest.mark.parametrize("name, joints, fix, undo", [
    ("millimetres", WALK * 1000, "look like millimetres; convert them to metres (joints / 1000)", lambda j: j / 1000),
    ("centimetres", WALK * 100, "look like centimetres; convert them to metres (joints / 100)", lambda j: j / 100),
    ("y and z swapped", WALK[..., [0, 2, 1]], "not y up; convert them with joints[..., [0, 2, 1]]",
     lambda j: j[..., [0, 2, 1]]),
    ("z up", WALK[..., [0, 2, 1]] * [1, -1, 1], "not y up; convert them with joints[..., [0, 2, 1]] * [1, 1, -1]",
     lambda j: j[..., [0, 2, 1]] * [1, 1, -1]),
    ("upside down", WALK * [1, -1, -1], "not y up; convert them with joints * [1, -1, -1]", lambda j: j * [1, -1, -1]),
])
def test_import_joints_refuses_implausible_motion_with_the_fix(name, joints, fix, undo, tmp_path):
    src = _joints_folder(tmp_path / "src", joints)
    with pytest.raises(DataError) as info:
        import_joints(src, str(tmp_path / "out"), progress=False)
    assert "walk.npy: the " in str(info.value) and str(info.value).endswith(fix), str(info.value)
    fixed = undo(np.asarray(joints, np.float32))  # the fix the message names gives the motion back
    np.testing.assert_allclose(fixed, WALK, atol=1e-3)
    assert implausible(fixed) is None


def test_plausible_motion_is_not_refused():
    rng = np.random.default_rng(3)
    assert all(implausible(random_motion(rng, 90, noise=0.01)) is None for _ in range(10))
    assert implausible(WALK) is None


def test_import_joints_input_errors_are_one_line(tmp_path, capsys):
    src = _joints_folder(tmp_path / "latin1", WALK, "walk\t0\t40\tgeh zum Stuhl, schön\n".encode("latin-1"))
    assert main(["import-joints", src, "--out", str(tmp_path / "o1")]) == 2
    assert "annotations.tsv: not UTF-8 text" in capsys.readouterr().err
    src = _joints_folder(tmp_path / "ok", WALK)
    for fps, message in (("1e9", "--fps must be a number in (0, 1000.0], got 1000000000.0"),
                         ("nan", "--fps must be a number in (0, 1000.0], got nan")):
        assert main(["import-joints", src, "--out", str(tmp_path / "o2"), "--fps", fps]) == 2
        assert message in _one_line_error(capsys, "import-joints")
    assert main(["import-joints", src, "--out", str(tmp_path / "o2"), "--fps", "0.1"]) == 2
    err = capsys.readouterr().err
    assert "walk.npy: 60 frames at 20 fps give fewer than 2 frames at --fps 0.1" in err and "Traceback" not in err
    assert not (tmp_path / "o2").exists()
    src = _joints_folder(tmp_path / "nested", WALK, meta="[" * 100_000 + "]" * 100_000)
    with pytest.raises(DataError, match=r"meta\.json: not valid JSON \(RecursionError"):
        import_joints(src, str(tmp_path / "o3"), progress=False)
    src = _joints_folder(tmp_path / "fast", WALK, meta=json.dumps({"fps": 48000}))
    with pytest.raises(DataError, match=r"fps of 'walk' must be a number in \(0, 1000.0\], got 48000"):
        import_joints(src, str(tmp_path / "o4"), progress=False)


def test_deeply_nested_dataset_json_is_a_problem_not_a_crash(broken_copy):
    with open(os.path.join(broken_copy, "dataset.json"), "w") as f:
        f.write("[" * 100_000 + "]" * 100_000)
    assert any("dataset.json: not valid JSON (RecursionError" in str(p) for p in validate_dataset(broken_copy))
    with pytest.raises(DataError, match=r"dataset\.json: not valid JSON \(RecursionError"):
        open_dataset(broken_copy)


# --------------------------------------------------------------------------------- the machine


def test_a_workdir_that_cannot_be_a_folder_is_refused_before_training(tiny_dataset, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    argv = ["train", "--config", "experiments/tokenizer.py:tiny", f"--config.data.root={tiny_dataset}"]
    assert main(argv + ["--workdir", str(blocker / "w")]) == 2
    assert f"{blocker / 'w'}: cannot be a folder: {blocker} is a file" in _one_line_error(capsys, "train")
    workdir = tmp_path / "w"
    workdir.mkdir()
    (workdir / "checkpoints").write_text("not a folder either")
    assert main(argv + ["--workdir", str(workdir)]) == 2
    assert f"{workdir / 'checkpoints'}: cannot be a folder" in _one_line_error(capsys, "train")
    assert sorted(os.listdir(workdir)) == ["checkpoints"]  # nothing written


def test_os_errors_of_the_machine_are_one_line(monkeypatch, capsys):
    from scemos_jax.commands import check_data

    def denied(args):
        raise PermissionError(13, "Permission denied", "/some/workdir/checkpoints/10")

    monkeypatch.setattr(check_data, "run", denied)
    assert main(["check-data", "anything"]) == 2
    assert _one_line_error(capsys, "check-data").endswith("/some/workdir/checkpoints/10: Permission denied")


def test_a_closed_pipe_ends_check_data_quietly(broken_copy):
    path = os.path.join(broken_copy, "motions", "sequences.json")
    with open(path) as f:
        records = json.load(f)
    records[0]["annotations"] = [{"start": 5, "end": 1, "text": "", "action": "walk"}] * 3000
    with open(path, "w") as f:
        json.dump(records, f)
    proc = subprocess.Popen([sys.executable, "-m", "scemos_jax", "check-data", broken_copy, "--all"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    first = proc.stdout.readline()
    proc.stdout.close()  # what `| head -1` does
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141
    assert b"annotation 0" in first
    assert "Traceback" not in err and "BrokenPipe" not in err, err


# ------------------------------------------------------------------------------------- noise


def test_a_video_written_after_jax_started_warns_of_no_fork(tmp_path):
    import jax

    from scemos_jax.viz.video import VideoWriter

    jax.numpy.ones(2).block_until_ready()  # JAX's threads and its at-fork warning are in place
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with VideoWriter(str(tmp_path / "v.mp4"), 10) as video:
            for _ in range(2):
                video.append(np.zeros((16, 16, 3), np.uint8))
    assert [str(w.message) for w in caught if "fork" in str(w.message)] == []
    assert (tmp_path / "v.mp4").stat().st_size > 0


@pytest.mark.parametrize("argv, message", [
    (["generate", "--workdir", "W", "--text", "walk", "--out", "O", "--out-fps", "1e9"],
     "--out-fps must be a number in (0, 1000], got 1000000000.0"),
    (["generate", "--workdir", "W", "--text", "walk", "--out", "O", "--out-fps", "0"],
     "--out-fps must be a number in (0, 1000], got 0.0"),
    (["tokenize", "--workdir", "W", "--batch", "0"], "--batch must be a positive integer, got 0"),
])
def test_absurd_command_line_numbers_are_one_line_errors(argv, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # W and O do not exist: the check comes before anything is read
    assert main(argv) == 2
    assert _one_line_error(capsys, argv[0]).endswith(message)
    assert os.listdir(tmp_path) == []


def _stub_generation(monkeypatch, tmp_path):
    """`scemos generate` with the models, the generation and the writers stubbed: what reaches them."""
    import types

    import scemos_jax.generate as generation
    import scemos_jax.generate.outputs as outputs

    calls = {}
    models = types.SimpleNamespace(workdir=str(tmp_path / "W"), ceiling_cut=2.0)
    monkeypatch.setattr(generation, "load_models", lambda workdir, which="latest": models)

    def fake_generate(models, scenes, texts, starts, yaws, **kw):
        calls["starts"] = starts
        return [types.SimpleNamespace(texts=texts[0], timing={}, scene_id=None, candidate=0, candidate_scores=None)]

    monkeypatch.setattr(generation, "generate", fake_generate)
    monkeypatch.setattr(outputs, "write_outputs", lambda *a, **k: dict(frames=1, npz="x.npz", bvh="x.bvh", mp4=None,
                                                                       png=None, bvh_fit_error_mm=0.0))
    room = str(tmp_path / "room.obj")
    _box_mesh().export(room)
    return calls, ["generate", "--workdir", models.workdir, "--scene-mesh", room, "--text", "walk", "--no-video"]


def test_generate_says_where_a_blocked_start_moved_to(tmp_path, monkeypatch, capsys):
    calls, argv = _stub_generation(monkeypatch, tmp_path)
    assert main(argv + ["--start", "10,10", "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert "scemos generate: --start 10,10 is outside the room" in err and "nearest free spot" in err, err
    [start] = calls["starts"]
    assert 0 < start[0] < 5 and 0 < start[1] < 4  # inside the 5 m x 4 m room


def test_generate_refuses_an_out_that_is_a_file_before_generating(tmp_path, monkeypatch, capsys):
    calls, argv = _stub_generation(monkeypatch, tmp_path)
    (tmp_path / "taken").write_text("mine")
    assert main(argv + ["--out", str(tmp_path / "taken")]) == 2
    assert str(tmp_path / "taken") in _one_line_error(capsys, "generate")
    assert calls == {} and (tmp_path / "taken").read_text() == "mine"


def test_a_closed_pipe_ends_help_quietly():
    # `scemos pipeline --config SPEC --help | head -1`: the usage line is read, the pipe closed, and
    # the config's key listing (printed after the config loads) meets the closed pipe.
    spec = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "experiments", "scemos.py") + ":tiny"
    proc = subprocess.Popen([sys.executable, "-m", "scemos_jax", "pipeline", "--config", spec, "--help"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    first = proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141
    assert first.startswith(b"usage: scemos pipeline")
    assert "Traceback" not in err and "BrokenPipe" not in err, err
