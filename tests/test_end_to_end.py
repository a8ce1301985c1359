"""The whole method on the procedural world: synth → `scemos pipeline` (tiny) → `scemos generate`.

One run, shared by the tests below: every model trains from its `tiny` config on real pipeline
data, the evaluation writes the report, and a generated motion comes out as .npz and .bvh.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from scemos_jax.cli import main
from scemos_jax.sources.procedural.world import synthesize

pytestmark = pytest.mark.slow

METRICS = ("fid", "diversity", "pfc", "foot_skate", "contact", "goal_reach",
           "penetration_mean_cm", "penetration_max_cm")


@pytest.fixture(scope="session")
def pipeline_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("e2e")
    data = synthesize(str(base / "data"), num_scenes=3, seed=3, sequences_per_scene=2, workers=1,
                      progress=False, max_seconds=25.0)
    work = base / "W"
    code = main(["pipeline", "--config", "experiments/scemos.py:tiny", "--workdir", str(work),
                 f"--config.data.root={data}"])
    assert code == 0
    return data, work


def _losses(train_workdir):
    with open(train_workdir / "metrics.jsonl") as f:
        return [json.loads(line)["loss"] for line in f if line.strip()]


def test_every_model_trained_on_pipeline_data(pipeline_run):
    _, work = pipeline_run
    for name in ("tokenizer", "planner", "refiner", "evaluator"):
        losses = _losses(work / name)
        assert len(losses) >= 2 and all(math.isfinite(x) for x in losses), name
    # the planner starts near chance over its vocabulary and must improve within its 20 steps
    planner = _losses(work / "planner")
    assert min(planner[-3:]) < planner[0]


def test_report_has_the_tables(pipeline_run):
    _, work = pipeline_run
    report = json.loads((work / "report.json").read_text())
    for row in ("ground truth", "SceMoS", "SceMoS without refiner"):
        assert set(METRICS) <= set(report["table1"][row])
    assert report["encoders"]["text"]["pretrained"] is True
    from scemos_jax.scene.mitsuba_variant import select_variant

    assert report["mitsuba_variant"] == select_variant(None)
    assert {"mpjpe_mm", "mpjve_mm"} <= set(next(iter(report["table2"].values())))
    assert "| SceMoS |" in (work / "report.md").read_text()
    scemos = report["table1"]["SceMoS"]
    assert 0.0 <= scemos["r_precision_top1"] <= scemos["r_precision_top2"] <= scemos["r_precision_top3"] <= 1.0
    assert scemos["mm_dist"] > 0 and "Text-to-motion metrics" in (work / "report.md").read_text()


def test_generate_writes_motion_and_bvh(pipeline_run, tmp_path):
    data, work = pipeline_run
    out = tmp_path / "out"
    code = main(["generate", "--workdir", str(work), "--data", str(data), "--text", "walk to the bed",
                 "--frames", "24", "--seed", "1", "--no-video", "--out", str(out)])
    assert code == 0
    npz = next(out.glob("*.npz"))
    motion = np.load(npz)
    joints = motion["joints"]
    assert joints.ndim == 3 and joints.shape[1:] == (22, 3) and np.isfinite(joints).all()
    assert len(joints) > 24  # written at --out-fps 30 from 10 fps model frames
    assert next(out.glob("*.bvh")).read_text().startswith("HIERARCHY")


def test_exported_weights_generate_as_the_trained_workdir(pipeline_run, tmp_path):
    """The trained run exported in float32: `generate --weights` gives the workdir's motion bit for
    bit, and `evaluate --weights` scores it on a world of another seed."""
    data, work = pipeline_run
    weights = tmp_path / "weights"
    assert main(["export-weights", "--workdir", str(work), "--out", str(weights), "--dtype", "float32"]) == 0
    manifest = json.loads((weights / "weights.json").read_text())
    assert manifest["total_bytes"] < 30e6 and {"tokenizer.safetensors", "planner.safetensors"} <= set(manifest["files"])
    joints = {}
    for flag, where in (("--workdir", work), ("--weights", weights)):
        out = tmp_path / f"out_{flag.strip('-')}"
        assert main(["generate", flag, str(where), "--data", str(data), "--text", "walk to the bed", "--frames", "16",
                     "--seed", "2", "--temperature", "0", "--no-video", "--out", str(out)]) == 0
        joints[flag] = np.load(next(out.glob("*.npz")))["joints"]
    np.testing.assert_array_equal(joints["--weights"], joints["--workdir"])
    other = synthesize(str(tmp_path / "other"), num_scenes=3, seed=11, sequences_per_scene=2, workers=1,
                       progress=False, max_seconds=25.0)
    report = tmp_path / "eval" / "report.json"
    assert main(["evaluate", "--weights", str(weights), "--data", str(other), "--out", str(report), "--no-progress",
                 "--config.evaluate.max_cases=4", "--config.evaluate.seeds=1"]) == 0
    assert "SceMoS" in json.loads(report.read_text())["table1"]
