"""`scemos export-weights` and `--weights`: a tiny pipeline workdir (random weights, written by the
real checkpoint code) exported, its manifest and digests, the same generation from the export as
from the workdir (float32: bit-equal; float16: close), corrupted files refused, and the evaluation
run from the export on a dataset."""

from __future__ import annotations

import hashlib
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import generate_workdir as gw  # noqa: E402

from scemos_jax import cli  # noqa: E402
from scemos_jax.configs import load_config, save_config  # noqa: E402
from scemos_jax.errors import DataError  # noqa: E402
from scemos_jax.generate import Ablations, generate, load_exported, load_models  # noqa: E402
from scemos_jax.generate import weights  # noqa: E402
from scemos_jax.train import variables_io  # noqa: E402
from scemos_jax.train.checkpoint import checkpoint_identity  # noqa: E402

MODELS = ("tokenizer", "planner", "refiner", "evaluator")


@pytest.fixture(scope="module")
def workdir(tmp_path_factory, tiny_dataset):
    """A pipeline workdir: the three generation models, the evaluator, stats.npz and config.json."""
    w = gw.write_tiny_workdir(tmp_path_factory.mktemp("export") / "W", data_root=tiny_dataset)
    evaluator = load_config("experiments/evaluator.py:tiny", [f"--config.encoders.text_dim={gw.TEXT_DIM}",
                                                              f"--config.data.root={tiny_dataset}"])
    gw.write_train_workdir(evaluator, w / "evaluator", seed=7)
    save_config(load_config("experiments/scemos.py:tiny", [f"--config.data.root={tiny_dataset}"]), w)
    return w


def _export(workdir, out, *extra) -> int:
    return cli.main(["export-weights", "--workdir", str(workdir), "--out", str(out), *extra])


@pytest.fixture(scope="module")
def exported(workdir, tmp_path_factory):
    """{dtype: folder} of the float32 and the default (float16) exports."""
    base = tmp_path_factory.mktemp("weights")
    assert _export(workdir, base / "f32", "--dtype", "float32") == 0
    assert _export(workdir, base / "f16") == 0
    return {"float32": base / "f32", "float16": base / "f16"}


def test_manifest_lists_every_file_with_its_size_and_sha256(exported, workdir):
    folder = exported["float16"]
    info = json.loads((folder / "weights.json").read_text())
    expected = {f"{m}.{ext}" for m in MODELS for ext in ("safetensors", "json")} | {"stats.npz", "pipeline.json"}
    assert set(info["files"]) == expected
    on_disk = {str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file()} - {"weights.json"}
    assert on_disk == expected
    for rel, entry in info["files"].items():
        data = (folder / rel).read_bytes()
        assert entry == {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    assert info["total_bytes"] == sum(e["bytes"] for e in info["files"].values()) < 30e6
    assert info["dtype"] == "float16" and info["checkpoint"] == "latest" and info["format"] == weights.FORMAT
    assert (folder / "stats.npz").read_bytes() == (workdir / "stats.npz").read_bytes()
    for m in MODELS:
        meta = json.loads((folder / f"{m}.json").read_text())
        step, digest = checkpoint_identity(workdir / m)
        assert meta["checkpoint"] == {"which": "latest", "step": step, "digest": digest}
        assert meta["config"] == json.loads((workdir / m / "config.json").read_text())
        assert meta["dataset"]["identity"] is not None  # the tiny dataset is here: its identity is recorded
    assert info["command"].startswith(f"scemos export-weights --workdir {workdir} --out {folder}")


def test_float16_halves_the_float32_export_and_keeps_integers(exported):
    from safetensors.numpy import load

    f16 = json.loads((exported["float16"] / "weights.json").read_text())["files"]["planner.safetensors"]["bytes"]
    f32 = json.loads((exported["float32"] / "weights.json").read_text())["files"]["planner.safetensors"]["bytes"]
    assert 0.45 < f16 / f32 < 0.55
    flat = load((exported["float16"] / "planner.safetensors").read_bytes())
    assert all(k.startswith("params/") for k in flat) and {a.dtype for a in flat.values()} == {np.dtype("float16")}
    tree = {"params": {"w": np.ones((2, 3), np.float32), "n": np.arange(3, dtype=np.int32),
                       "scale": np.float32(0.5)},
            "stats": {"seen": np.array([True, False])}}
    for dtype in weights.DTYPES:
        back = variables_io.decode_variables(variables_io.encode_variables(tree, dtype), "x")
        assert back["params"]["w"].dtype == np.float32 and back["params"]["n"].dtype == np.int32
        assert back["params"]["scale"].shape == () and back["params"]["scale"] == 0.5
        np.testing.assert_array_equal(back["params"]["n"], tree["params"]["n"])
        np.testing.assert_array_equal(back["stats"]["seen"], tree["stats"]["seen"])


def _walk(models, teacher=None):
    from test_generate import floor

    [m] = generate(models, [floor(boxes=[(1.0, 1.0, 0.4, 0.5)])], ["walk to the sofa"], np.array([[4.0, 4.0]]),
                   [0.3], frames=12, seed=0, greedy=True, stop_at_end=False, ablations=Ablations(teacher_tokens=teacher))
    return m


def test_float32_export_generates_bit_equal_float16_close(workdir, exported):
    text = gw.HashedTextEncoder()
    ref = _walk(load_models(workdir, text_encoder=text))
    same = _walk(load_exported(exported["float32"], text_encoder=text))
    np.testing.assert_array_equal(same.joints, ref.joints)
    np.testing.assert_array_equal(same.tokens, ref.tokens)
    # float16 weights: greedy sampling may flip a near tie, so decode the same tokens and compare poses
    half = _walk(load_exported(exported["float16"], text_encoder=text), teacher=np.asarray(ref.tokens)[None])
    err = np.abs(np.asarray(half.joints) - np.asarray(ref.joints)).max()
    assert err < 1e-3, f"float16 export moved a joint by {err * 1000:.2f} mm"  # 1.2 µm when written


def test_corrupted_file_is_refused_in_one_line(exported, tmp_path, tiny_dataset):
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(exported["float16"], broken)
    path = broken / "planner.safetensors"
    data = bytearray(path.read_bytes())
    data[-1] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(DataError, match="planner.safetensors: SHA-256 does not match weights.json"):
        load_exported(broken, text_encoder=gw.HashedTextEncoder())
    proc = subprocess.run([sys.executable, "-m", "scemos_jax", "generate", "--weights", str(broken), "--data",
                           tiny_dataset, "--text", "walk", "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "planner.safetensors: SHA-256 does not match" in proc.stderr


def test_export_refuses_to_overwrite_and_above_the_size_cap(workdir, exported, tmp_path):
    folder = exported["float16"]
    before = (folder / "weights.json").read_text()
    assert _export(workdir, folder) == 2  # an earlier export: only with --overwrite
    assert (folder / "weights.json").read_text() == before
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    assert _export(workdir, mine, "--overwrite") == 2  # not an export: never
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]
    assert _export(workdir, tmp_path / "big", "--max-mb", "0.01") == 2
    assert not (tmp_path / "big").exists()
    again = tmp_path / "again"
    assert _export(workdir, again, "--dtype", "float32") == 0
    assert _export(workdir, again, "--overwrite") == 0
    assert json.loads((again / "weights.json").read_text())["dtype"] == "float16"


def test_a1_baseline_exports_with_its_flag(workdir, tmp_path):
    import shutil

    import jax

    assert _export(workdir, tmp_path / "none", "--a1") == 2  # no baseline trained: refused, not skipped
    w = tmp_path / "W"
    shutil.copytree(workdir, w)
    a1 = gw.write_tiny_workdir(w / "baselines" / "a1")
    assert _export(w, tmp_path / "out", "--a1") == 0
    info = json.loads((tmp_path / "out" / "weights.json").read_text())
    assert info["a1"] and {f"a1/{m}.{ext}" for m in MODELS[:3] for ext in ("safetensors", "json")} | {"a1/stats.npz"} \
        <= set(info["files"])
    got = load_exported(tmp_path / "out", part="a1", text_encoder=gw.HashedTextEncoder())
    ref = load_models(a1, text_encoder=gw.HashedTextEncoder())
    close = jax.tree.map(lambda a, b: np.allclose(a, b, rtol=2e-3, atol=1e-4), got.planner_params,
                         ref.planner_params)
    assert all(jax.tree.leaves(close)) and got.weights == str((tmp_path / "out").resolve())


def test_a1_baseline_carries_over_from_an_earlier_export(workdir, tmp_path, tiny_dataset):
    import shutil

    w = tmp_path / "W"
    shutil.copytree(workdir, w)
    gw.write_tiny_workdir(w / "baselines" / "a1", data_root=tiny_dataset)  # a baseline of the same data
    assert _export(w, tmp_path / "old", "--a1") == 0
    with pytest.raises(SystemExit):
        _export(workdir, tmp_path / "both", "--a1", "--a1-from", str(tmp_path / "old"))
    assert _export(workdir, tmp_path / "new", "--a1-from", str(tmp_path / "old")) == 0
    old = json.loads((tmp_path / "old" / "weights.json").read_text())
    new = json.loads((tmp_path / "new" / "weights.json").read_text())
    a1 = {rel for rel in old["files"] if rel.startswith("a1/")}
    assert a1 and {rel: new["files"][rel] for rel in a1} == {rel: old["files"][rel] for rel in a1}
    assert new["a1"] and new["a1_source"] == {k: old[k] for k in ("workdir", "command", "commit")}
    load_exported(tmp_path / "new", part="a1", text_encoder=gw.HashedTextEncoder())
    # carried over again, it still names where the baseline was trained
    assert _export(workdir, tmp_path / "newer", "--a1-from", str(tmp_path / "new")) == 0
    assert json.loads((tmp_path / "newer" / "weights.json").read_text())["a1_source"] == new["a1_source"]
    assert _export(workdir, tmp_path / "none", "--a1-from", str(tmp_path / "new"), "--dtype", "float32") == 0
    assert _export(workdir, tmp_path / "x", "--a1-from", str(tmp_path / "none" / "..")) == 2  # not an export
    no_a1 = tmp_path / "plain"
    assert _export(workdir, no_a1) == 0
    assert _export(workdir, tmp_path / "y", "--a1-from", str(no_a1)) == 2
    with pytest.raises(DataError, match="a baseline compares only on the same data"):
        weights.a1_files(weights.Export(tmp_path / "old"), {"root": "elsewhere", "identity": "0" * 16})


def test_weights_by_name_resolve_to_the_shipped_release(exported, monkeypatch, tmp_path):
    import shutil

    shipped = tmp_path / "shipped"
    shutil.copytree(exported["float16"], shipped / "tinyrelease")
    monkeypatch.setattr(weights, "shipped_weights_dir", lambda: shipped)
    assert weights.resolve("tinyrelease") == shipped / "tinyrelease"
    with pytest.raises(DataError, match="shipped: tinyrelease"):
        weights.resolve("nosuchrelease")


def test_generate_cli_from_weights_and_data(exported, tiny_dataset, tmp_path):
    out = tmp_path / "out"
    code = cli.main(["generate", "--weights", str(exported["float16"]), "--data", tiny_dataset, "--text",
                     "walk to the blue sofa", "--frames", "8", "--seed", "3", "--no-video", "--out", str(out)])
    assert code == 0
    with np.load(out / "room_c_seed3.npz") as d:  # the tiny dataset's first test scene
        assert d["joints"].shape[1:] == (22, 3) and np.isfinite(d["joints"]).all()
    # --checkpoint picks a workdir's checkpoint; an export holds one
    assert cli.main(["generate", "--weights", str(exported["float16"]), "--checkpoint", "best", "--data",
                     tiny_dataset, "--text", "walk", "--out", str(tmp_path / "o2")]) == 2


def test_evaluate_from_weights_on_another_dataset(exported, tmp_path):
    from pipeline_fixtures import write_long_dataset

    data = write_long_dataset(tmp_path / "long")  # not the dataset the models were exported with
    out = tmp_path / "eval" / "report.json"
    code = cli.main(["evaluate", "--weights", str(exported["float16"]), "--data", data, "--out", str(out),
                     "--no-progress", "--config.evaluate.max_cases=2", "--config.evaluate.seeds=1",
                     "--config.evaluate.voxel=0.1", "--noconfig.evaluate.shuffled_bev"])
    assert code == 0
    report = json.loads(out.read_text())
    assert report["models"]["weights"] == str(exported["float16"].resolve())
    assert report["dataset"]["root"] == str(pathlib.Path(data).resolve())
    assert report["manifest"]["num_cases"] >= 1 and "SceMoS" in report["table1"]
    assert any("Table 2" in n for n in report["notes"])  # no stored reconstructions in an export
    assert (out.parent / "report.md").is_file() and (out.parent / "report.manifest.json").is_file()
    assert set(report["checkpoints"]) == {"which", *MODELS}


def test_the_export_carries_the_goal_steering_table(workdir, tmp_path):
    from test_steering import check_table, write_tokens

    if not (workdir / "tokenizer" / "tokens").exists():
        write_tokens(workdir)  # the planner has no goal input: generation is unchanged (steer 0)
    assert _export(workdir, tmp_path / "out") == 0
    info = json.loads((tmp_path / "out" / "tokenizer.json").read_text())
    assert len(info["code_motion"]) == load_models(workdir, text_encoder=gw.HashedTextEncoder()).codebook_size
    check_table(load_exported(tmp_path / "out", text_encoder=gw.HashedTextEncoder()).code_motion)
