"""The report: Table 1 rows carry exactly the metric names, report.json/.md are written atomically."""

from __future__ import annotations

import json

import numpy as np
import pytest

from generate_workdir import walking_stats, write_train_workdir
from pipeline_fixtures import write_long_dataset
from scemos_jax.configs import load_config
from scemos_jax.dataset import open_dataset
from scemos_jax.evaluate.embed import MotionEmbedder
from scemos_jax.evaluate.manifest import build_manifest
from scemos_jax.evaluate.report import write_report
from scemos_jax.evaluate.case_scores import stratified
from scemos_jax.evaluate.runner import (TABLE1_METRICS, SceneCache, ground_truth_motions, score_cases, score_row,
                                       teacher_cases, text_motion_scores)


@pytest.fixture(scope="session")
def scored(tmp_path_factory):
    base = tmp_path_factory.mktemp("report")
    root = write_long_dataset(base / "data")
    evaluator = load_config("experiments/evaluator.py:tiny", ["--config.encoders.text_dim=384"])
    write_train_workdir(evaluator, base / "evaluator", seed=0)  # random weights, real checkpoint
    embedder = MotionEmbedder(base / "evaluator", walking_stats())
    ds = open_dataset(root)
    cases = build_manifest(root, 10.0, 8, 80, 16, 0)["cases"]
    cases = cases * 4  # four copies: enough embeddings for the ground-truth halves
    gt = ground_truth_motions(ds, cases, 10.0)
    emb = embedder.embed(gt, 10.0)
    scores = score_cases(gt, cases, SceneCache(ds, 0.05), 10.0)
    row = score_row(gt, scores, emb, embedder, 10.0)
    return base, row, emb, scores, cases


def test_row_has_exactly_the_metric_names(scored):
    _, row, _, _, _ = scored
    assert set(row) == set(TABLE1_METRICS) | {"counts"}
    assert row["fid"] == pytest.approx(0.0, abs=1e-6)  # the set compared with itself
    assert row["contact"] is None and row["goal_reach"] is None and row["on_target"] is None  # no target
    # the straight walk through the table collides in some frames, not all
    assert 0.0 < row["collision_share"] < 1.0
    # c_walk's straight line crosses the 0.75 m table of the fixture room: its legs go through it
    assert 0.0 < row["penetration_mean_cm"] < row["penetration_max_cm"] <= 75.0
    assert row["counts"]["cases"] == 4


def test_text_motion_scores_of_a_row():
    # Motions embedded exactly on their texts: perfect retrieval, zero MM-Dist; two seeds 0.6 apart.
    text = np.eye(4)
    second = text + np.array([0.6, 0.0, 0.0, 0.0])
    scores = text_motion_scores([text, second], text, seed=0)
    assert scores["r_precision_top1"] == 1.0 and scores["r_precision_top3"] == 1.0
    assert scores["mm_dist"] == 0.0 and scores["multimodality"] == pytest.approx(0.6)
    assert text_motion_scores([text], text, seed=0)["multimodality"] is None  # one seed: no MultiModality


def test_texts_embed_with_the_evaluator(scored):
    base = scored[0]
    from generate_workdir import HashedTextEncoder

    embedder = MotionEmbedder(base / "evaluator", walking_stats())
    emb = embedder.embed_texts(["walk to the bed", "sit down", "walk to the bed"], HashedTextEncoder(dim=384))
    assert emb.shape[0] == 3 and np.allclose(np.linalg.norm(emb, axis=1), 1.0, atol=1e-5)  # unit vectors
    np.testing.assert_allclose(emb[0], emb[2], atol=1e-6)
    assert not np.allclose(emb[0], emb[1])


def test_report_files(scored):
    base, row, _, scores, cases = scored
    strata = stratified({"ground truth": [scores]}, [c["stratum"] for c in cases], seed=0)
    report = {"dataset": {"name": "long", "source": "hand-made", "identity": "x", "root": "r", "split": "test"},
              "encoders": {"text": {"name": "minilm", "pretrained": True, "checkpoint": ""},
                           "bev": {"name": "cnn", "pretrained": False, "checkpoint": ""}},
              "seeds": {"config": 0, "evaluate": 0, "cases": [0], "paired": 1}, "commit": None,
              "manifest": {"version": 1, "hash": "ab" * 32, "num_cases": 4}, "fps": 10.0,
              "table1": {"ground truth": row}, "strata": strata, "paired": {}, "table2": {"tok": {"mpjpe_mm": 1.0, "mpjve_mm": 2.0,
                                                                  "penetration_mean_cm": 0.0, "penetration_max_cm": 0.0}},
              "notes": ["a note"]}
    write_report(report, base / "report.json")
    assert json.loads((base / "report.json").read_text())["table1"]["ground truth"]["pfc"] == row["pfc"]
    md = (base / "report.md").read_text()
    assert "| ground truth |" in md and "| tok | 1 | 2 |" in md and "a note" in md
    assert "### in place (4 cases)" in md and "### navigation (0 cases)" in md
    share = strata["in place"]["rows"]["ground truth"]["collision_share"]
    assert share["value"] == pytest.approx(row["collision_share"]) and share["low"] <= share["value"] <= share["high"]
    assert f"| ground truth | 1 | – | – | – | {share['value']:.3g} [" in md  # value [low, high]


class _Codes:
    """A TokenStore stand-in: sequence s's codes are 100, 101, ... (one per 4 model frames)."""

    def __init__(self, ds, fps):
        self.n = {s.id: len(s.joints) * fps // s.fps // 4 for s in ds.sequences()}

    def sequence_codes(self, seq_id):
        return np.arange(100, 100 + int(self.n[seq_id]), dtype=np.int32)


def test_teacher_cases_start_where_the_token_of_the_first_frame_begins(scored):
    base, _, _, _, cases = scored
    ds = open_dataset(str(base / "data"))
    # c_walk: 200 capture frames at 20 fps = 25 tokens at 10 fps. From capture frame 50 (model frame
    # 25) the token holding it is 6 (model frame 24 = capture frame 48); 80 frames = 20 tokens, of
    # which the sequence holds 19 (6..24): the last code repeats.
    case = dict(cases[0], capture=[50, 200], frames=80)
    [moved], [tokens] = teacher_cases(ds, [case], _Codes(ds, 10), 10.0, 4)
    np.testing.assert_array_equal(tokens, list(range(106, 125)) + [124])
    joints = np.asarray(ds.sequence("c_walk").joints, np.float64)
    assert moved["start"] == pytest.approx(joints[48, 0, [0, 2]].tolist())
    assert moved["id"] == case["id"] and moved["frames"] == 80
