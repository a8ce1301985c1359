"""Nothing a user owns is ever deleted, and one writer per folder (scemos_jax/folder_safety.py).

Each command that removes or replaces files: `--overwrite` replaces only a dataset scemos wrote;
an output that is, contains or lies inside an input is refused; the cache, the pipeline's stages,
generate's and evaluate's outputs replace only what scemos made; keep_checkpoints < 1 is refused.
Each folder that is written has one writer: a second process is told which folder and which pid
holds it, a killed holder does not leave it stuck, and a failed start does not block the corrected run.
"""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import signal
import subprocess
import sys
import types

import numpy as np
import pytest

from conftest import write_tiny_dataset
from scemos_jax import folder_safety
from scemos_jax.cli import main
from scemos_jax.configs import load_config, save_config
from scemos_jax.errors import DataError, ScemosError
from scemos_jax.folder_safety import FolderInUse, UnsafeOutput

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import train_toy  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXP = ROOT / "experiments"

# A second process that holds a folder's lock until its stdin closes (or it is killed).
_HOLDER = """
import sys
from scemos_jax.folder_safety import folder_lock, target_lock
with (target_lock if sys.argv[1] == "target" else folder_lock)(sys.argv[2]):
    print("held", flush=True)
    sys.stdin.read()
"""


@contextlib.contextmanager
def held_by_child(path, kind: str = "folder"):
    proc = subprocess.Popen([sys.executable, "-c", _HOLDER, kind, str(path)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "held"
        yield proc
    finally:
        if proc.poll() is None:  # let it go (closing stdin): it removes its lock file
            proc.stdin.close()
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
        proc.wait()


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


def _tree(path) -> dict:
    out = {}
    for dirpath, _, files in os.walk(path):
        for f in files:
            p = os.path.join(dirpath, f)
            out[os.path.relpath(p, path)] = open(p, "rb").read()
    return out


# ------------------------------------------------------------------------------- datasets


def test_synth_overwrite_refuses_a_folder_of_user_files(tmp_path, capsys):
    x = tmp_path / "x"
    x.mkdir()
    (x / "important.txt").write_text("precious")
    assert main(["synth", "--out", str(x), "--scenes", "2", "--overwrite", "--no-progress"]) == 2
    err = _one_line_error(capsys)
    assert "not a scemos dataset" in err and "pick an empty or new folder" in err
    assert (x / "important.txt").read_text() == "precious"
    assert sorted(os.listdir(tmp_path)) == ["x"]  # no lock or temporary folder left beside it


def test_overwrite_refuses_a_dataset_holding_user_files(tmp_path):
    d = write_tiny_dataset(tmp_path / "d")
    (d / "notes.txt").write_text("mine")
    (d / "scenes" / "room_a" / "sofa.blend").write_bytes(b"mine too")
    before = _tree(d)
    with pytest.raises(UnsafeOutput, match=r"notes\.txt.*room_a/sofa\.blend.*--overwrite would delete them"):
        write_tiny_dataset(d, overwrite=True)
    assert _tree(d) == before


def test_overwrite_replaces_a_dataset_scemos_wrote_with_its_cache(tmp_path):
    d = write_tiny_dataset(tmp_path / "d")
    part = d / "cache" / "motion-0123456789abcdef"
    part.mkdir(parents=True)
    (part / "meta.json").write_text("{}")
    assert folder_safety.dataset_strays(d) == []
    write_tiny_dataset(d, overwrite=True)
    assert not (d / "cache").exists() and (d / "dataset.json").is_file()


def test_an_empty_folder_is_written_without_overwrite(tmp_path):
    (tmp_path / "empty").mkdir()
    write_tiny_dataset(tmp_path / "empty")
    assert (tmp_path / "empty" / "dataset.json").is_file()
    (tmp_path / "file").write_text("not a folder")
    with pytest.raises(UnsafeOutput, match="is a file"):
        write_tiny_dataset(tmp_path / "file", overwrite=True)


def _joints_source(src: pathlib.Path) -> pathlib.Path:
    (src / "joints").mkdir(parents=True)
    np.save(src / "joints" / "walk.npy", np.zeros((30, 22, 3), np.float32))
    (src / "scene.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 0 1\nf 1 2 3\n")
    return src


@pytest.mark.parametrize("where, how", [("same", "is"), ("parent", "contains"), ("inside", "lies inside")])
def test_import_joints_never_writes_over_its_source(tmp_path, capsys, where, how):
    src = _joints_source(tmp_path / "parent" / "src")
    out = {"same": src, "parent": src.parent, "inside": src / "dataset"}[where]
    before = _tree(tmp_path)
    assert main(["import-joints", str(src), "--out", str(out), "--overwrite"]) == 2
    err = _one_line_error(capsys)
    assert f"{how} the input SRC" in err
    assert _tree(tmp_path) == before and not (src / "dataset").exists()


def test_import_trumans_never_writes_over_its_source(tmp_path, capsys):
    src = tmp_path / "trumans"
    src.mkdir()
    (src / "human_joints.npy").write_bytes(b"mine")
    assert main(["import-trumans", str(src), "--out", str(src), "--overwrite"]) == 2
    assert "is the input SRC" in _one_line_error(capsys)
    assert (src / "human_joints.npy").read_bytes() == b"mine"


def test_a_second_dataset_writer_is_refused_and_a_killed_one_does_not_block(tmp_path):
    out = tmp_path / "d"
    with held_by_child(out, "target") as holder:
        with pytest.raises(FolderInUse, match=rf"{out} is in use by pid {holder.pid}\b"):
            write_tiny_dataset(out)
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait()
    assert (tmp_path / ".d.scemos-lock").exists()  # the killed holder's file stays; its lock does not
    write_tiny_dataset(out)
    assert sorted(os.listdir(tmp_path)) == ["d"]


# ---------------------------------------------------------------------------------- cache


def _tokenizer_config(root, *more):
    return load_config(f"{EXP}/tokenizer.py:tiny", [f"--config.data.root={root}", *more])


@pytest.mark.parametrize("where", ["root", "inside", "parent"])
def test_the_cache_is_never_written_among_the_dataset(tmp_path, where):
    from scemos_jax.features.prepare import prepare

    d = write_tiny_dataset(tmp_path / "d")
    cache_dir = {"root": d, "inside": d / "motions" / "cache", "parent": tmp_path}[where]
    before = _tree(tmp_path)
    with pytest.raises(UnsafeOutput, match="config.data.cache_dir .* the dataset"):
        prepare(_tokenizer_config(d, f"--config.data.cache_dir={cache_dir}"), ["motion"], 1, progress=False)
    assert _tree(tmp_path) == before


def test_a_cache_part_has_one_builder(tmp_path):
    from scemos_jax.features import cache
    from scemos_jax.features.prepare import prepare

    d = write_tiny_dataset(tmp_path / "d")
    config = _tokenizer_config(d)
    part = cache.part_dir(config, "motion")
    with held_by_child(part) as holder:
        with pytest.raises(FolderInUse, match=f"pid {holder.pid}"):
            prepare(config, ["motion"], 1, progress=False)
    assert prepare(config, ["motion"], 1, progress=False) == {"motion": "built"}
    assert not os.path.exists(os.path.join(part, folder_safety.LOCK_NAME))


# ------------------------------------------------------------------------------ training


def _toy(**overrides):
    config = train_toy.toy_config(**{"total_steps": 2, "checkpoint_every": 2, **overrides})
    return config, train_toy.make_task(config)


@pytest.mark.parametrize("keep", [0, -1])
def test_keep_checkpoints_below_one_is_refused_up_front(tmp_path, keep):
    from scemos_jax.train.loop import train

    config, task = _toy(keep_checkpoints=keep)
    with pytest.raises(ScemosError, match=r"keep_checkpoints = -?\d: must be a positive integer") as e:
        train(config, tmp_path / "w", task, progress=False)
    assert len(str(e.value).splitlines()) == 1
    assert not (tmp_path / "w").exists()


def test_scemos_train_refuses_keep_checkpoints_0_before_touching_the_workdir(tiny_dataset, tmp_path, capsys):
    w = tmp_path / "w"
    assert main(["train", "--config", f"{EXP}/tokenizer.py:tiny", "--workdir", str(w),
                 f"--config.data.root={tiny_dataset}", "--config.keep_checkpoints=0"]) == 2
    assert "keep_checkpoints = 0: must be a positive integer" in _one_line_error(capsys)
    assert not w.exists()


def test_train_refuses_a_folder_it_did_not_make(tmp_path):
    from scemos_jax.train.loop import train

    config, task = _toy()
    hf = tmp_path / "hf"
    hf.mkdir()
    (hf / "config.json").write_text('{"model_type": "bert"}')
    with pytest.raises(UnsafeOutput, match="not a config that scemos train wrote"):
        train(config, hf, task, progress=False)
    assert os.listdir(hf) == ["config.json"] and "bert" in (hf / "config.json").read_text()
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "metrics.jsonl").write_text("my own numbers\n")
    with pytest.raises(UnsafeOutput, match="not a training workdir.*metrics.jsonl"):
        train(config, logs, task, progress=False)
    assert (logs / "metrics.jsonl").read_text() == "my own numbers\n"


def test_one_trainer_per_workdir_and_a_killed_one_does_not_block(tmp_path):
    from scemos_jax.train.loop import train

    config, task = _toy()
    w = tmp_path / "w"
    with held_by_child(w) as holder:
        with pytest.raises(FolderInUse) as e:
            train(config, w, task, progress=False)
        message = str(e.value)
        assert f"{w} is in use by pid {holder.pid}" in message and len(message.splitlines()) == 1
        assert os.listdir(w) == [folder_safety.LOCK_NAME]  # nothing of the refused run was written
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait()
    state = train(config, w, task, progress=False)
    assert int(state.step) == 2 and (w / "checkpoints" / "2").is_dir()
    assert not (w / folder_safety.LOCK_NAME).exists()


def test_a_failed_start_does_not_block_the_corrected_command(tmp_path, capfd):
    from scemos_jax.train.loop import train

    w = tmp_path / "w"
    bad, bad_task = _toy(batch_size=-4)
    with pytest.raises(Exception):
        train(bad, w, bad_task, progress=False)
    assert not (w / "config.json").exists()
    # A run that wrote its config and died before its first checkpoint (as older versions did).
    save_config(bad, w)
    good, task = _toy()
    state = train(good, w, task, progress=False)
    assert int(state.step) == 2
    assert "saved no checkpoint; starting afresh" in capfd.readouterr().err
    assert json.loads((w / "config.json").read_text())["batch_size"] == good.batch_size
    # Once a checkpoint exists, another config is refused as before.
    other, other_task = _toy(batch_size=4)
    with pytest.raises(ScemosError, match="different config.*batch_size"):
        train(other, w, other_task, progress=False)


# ------------------------------------------------------------------------------- pipeline


def _pipeline_config(root):
    return load_config(f"{EXP}/scemos.py:tiny", [f"--config.data.root={root}"])


def test_one_pipeline_per_workdir(tiny_dataset, tmp_path, capsys):
    w = tmp_path / "W"
    with held_by_child(w) as holder:
        assert main(["pipeline", "--config", f"{EXP}/scemos.py:tiny", "--workdir", str(w),
                     f"--config.data.root={tiny_dataset}", "--no-progress"]) == 2
        err = _one_line_error(capsys)
        assert f"{w} is in use by pid {holder.pid}" in err
    assert os.listdir(w) == []


def test_pipeline_refuses_a_folder_it_did_not_make(tiny_dataset, tmp_path):
    from scemos_jax.pipeline import run_pipeline

    w = tmp_path / "W"
    w.mkdir()
    (w / "report.md").write_text("my report")
    with pytest.raises(UnsafeOutput, match=r"not a pipeline workdir.*report\.md"):
        run_pipeline(_pipeline_config(tiny_dataset), w, progress=False, log=lambda line: None)
    (w / "config.json").write_text('{"task": "tokenizer", "total_steps": 3}')  # a training workdir
    with pytest.raises(UnsafeOutput, match="not a config that scemos pipeline wrote"):
        run_pipeline(_pipeline_config(tiny_dataset), w, progress=False, log=lambda line: None)
    assert sorted(os.listdir(w)) == ["config.json", "report.md"]


def test_forced_stage_rerun_keeps_every_older_run(tmp_path):
    from scemos_jax.pipeline import markers, stages

    w = tmp_path / "W"
    folder = w / "tokenizer"
    ctx = stages.Context(None, w, True, False, None, lambda line: None)
    stage = stages.Stage("tokenizer", (), None, None, folder)
    for run, old_hash in enumerate(["h1", "h2", "h1"]):
        folder.mkdir(parents=True)
        (folder / "model").write_text(f"run {run}")
        markers.write_marker(w, "tokenizer", old_hash, 1.0, {})
        stages._check_stale(ctx, stage, "new")
    kept = {p.name: (p / "model").read_text() for p in w.iterdir() if p.name.startswith("tokenizer.")}
    assert kept == {"tokenizer.stale-h1": "run 0", "tokenizer.stale-h2": "run 1", "tokenizer.stale-h1-2": "run 2"}


# -------------------------------------------------------------------- generate and evaluate


def _generate_args(out, **more):
    # what argparse gives `scemos generate --workdir W`: --weights absent
    base = dict(out=str(out), seed=3, no_video=False, strip=False, scene_mesh=None, data=None, workdir="W", weights=None)
    return types.SimpleNamespace(**{**base, **more})


def test_generate_writes_apart_from_its_inputs_and_over_its_own_outputs_only(tmp_path):
    from scemos_jax.commands.generate import _check_out

    w, data = tmp_path / "W", tmp_path / "data"
    w.mkdir()
    data.mkdir()
    models = types.SimpleNamespace(workdir=str(w), weights="")
    for out, how in [(w, "is the input --workdir"), (w / "samples", "lies inside the input --workdir"),
                     (data / "out", "lies inside the input the dataset")]:
        with pytest.raises(UnsafeOutput, match=how):
            _check_out(_generate_args(out, data=str(data)), models, "room_c")
    _check_out(_generate_args(tmp_path, data=str(data)), models, "room_c")  # beside them: fine
    out = tmp_path / "out"
    out.mkdir()
    (out / "room_c_seed3.bvh").write_text("my own animation")
    with pytest.raises(UnsafeOutput, match=r"not a generated motion.*room_c_seed3\.bvh"):
        _check_out(_generate_args(out, data=str(data)), models, "room_c")
    np.savez(out / "room_c_seed3.npz", joints=np.zeros((2, 22, 3)), texts=np.asarray(["walk"]), seed=3,
             spans=np.zeros((1, 2)), bvh_fit_error_mm=np.zeros(2))  # an earlier generation's outputs
    _check_out(_generate_args(out, data=str(data)), models, "room_c")
    (tmp_path / "file").write_text("x")
    with pytest.raises(ScemosError, match="is a file"):
        _check_out(_generate_args(tmp_path / "file", data=str(data)), models, "room_c")


def test_evaluate_out_replaces_only_a_report(tmp_path, capsys):
    w = tmp_path / "W"
    w.mkdir()
    (w / "config.json").write_text(json.dumps({"tokenizer": {}, "planner": {}, "evaluate": {}}))
    (tmp_path / "notes.md").write_text("my notes")
    assert main(["evaluate", "--workdir", str(w), "--out", str(tmp_path / "notes.json")]) == 2
    assert "notes.md" in _one_line_error(capsys)
    assert (tmp_path / "notes.md").read_text() == "my notes"


def test_demo_refuses_a_folder_whose_report_it_did_not_write(tmp_path, capsys):
    (tmp_path / "report.md").write_text("my report")
    assert main(["demo", "--out", str(tmp_path)]) == 2
    assert "not a demo folder" in _one_line_error(capsys)
    assert sorted(os.listdir(tmp_path)) == ["report.md"]


# ------------------------------------------------------------------------------- the helpers


def test_overlap_and_free_names(tmp_path):
    assert folder_safety.overlap(tmp_path / "a", tmp_path / "a") == "is"
    assert folder_safety.overlap(tmp_path, tmp_path / "a") == "contains"
    assert folder_safety.overlap(tmp_path / "a" / "b", tmp_path / "a") == "lies inside"
    assert folder_safety.overlap(tmp_path / "ab", tmp_path / "a") is None
    (tmp_path / "x").mkdir()
    assert folder_safety.free_name(tmp_path / "y") == tmp_path / "y"
    assert folder_safety.free_name(tmp_path / "x") == tmp_path / "x-2"


def test_locks_are_reentrant_in_a_process_and_exclusive_across_processes(tmp_path):
    with folder_safety.folder_lock(tmp_path / "w"):
        with folder_safety.folder_lock(tmp_path / "w"):
            pass
        assert (tmp_path / "w" / folder_safety.LOCK_NAME).exists()  # still held by the outer block
        child = subprocess.run([sys.executable, "-c", _HOLDER, "folder", str(tmp_path / "w")], input="",
                               capture_output=True, text=True)
        assert child.returncode == 1 and f"in use by pid {os.getpid()}" in child.stderr
    assert os.listdir(tmp_path / "w") == []


def test_the_dataset_format_error_is_kept_without_overwrite(tmp_path):
    d = write_tiny_dataset(tmp_path / "d")
    with pytest.raises(DataError, match="already exists; pass overwrite=True"):
        write_tiny_dataset(d)
