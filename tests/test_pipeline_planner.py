"""Planner spans: context + span + END, masks, long annotations cut into windows; the training draws
(chunk starts inside annotations, rows from BOS), goal targets and navigation oversampling."""

from __future__ import annotations

import numpy as np
import pytest

from scemos_jax.train.input_pipeline import oversample, planner_data
from scemos_jax.features.planner_samples import (Span, annotation_tokens, draw_chunk, is_navigation, planner_row,
                                             span_goal, special_ids, split_span)
from scemos_jax.errors import ScemosError

K = 32
IDS = special_ids(K)


def test_span_without_context_starts_with_bos():
    codes = np.arange(10, 20)
    row = planner_row(codes, Span(0, 3, True), seq_len=8, window_tokens=4, codebook_size=K)
    assert row["tokens"].tolist() == [IDS["bos"], 10, 11, 12] + [IDS["pad"]] * 4
    assert row["targets"].tolist() == [10, 11, 12, IDS["end"]] + [IDS["pad"]] * 4
    assert row["loss_mask"].tolist() == [1, 1, 1, 1, 0, 0, 0, 0]


def test_context_is_input_only_and_capped():
    codes = np.arange(10, 20)
    row = planner_row(codes, Span(6, 9, True), seq_len=8, window_tokens=4, codebook_size=K)
    # context = the 8 - 1 - 4 = 3 tokens before the span
    assert row["tokens"].tolist() == [13, 14, 15, 16, 17, 18, IDS["pad"], IDS["pad"]]
    assert row["targets"].tolist() == [14, 15, 16, 17, 18, IDS["end"], IDS["pad"], IDS["pad"]]
    assert row["loss_mask"].tolist() == [0, 0, 1, 1, 1, 1, 0, 0]


def test_continuing_chunk_has_no_end():
    codes = np.arange(10, 20)
    row = planner_row(codes, Span(2, 6, False), seq_len=8, window_tokens=4, codebook_size=K)
    assert IDS["end"] not in row["targets"].tolist()
    assert row["targets"][row["loss_mask"] > 0].tolist() == [12, 13, 14, 15]


def test_long_annotation_splits_into_windows():
    spans = split_span(3, 48, 20)
    assert [(s.start, s.end, s.ends) for s in spans] == [(3, 23, False), (23, 43, False), (43, 48, True)]
    # capture frames [0, 150) at 30 fps -> model frames [0, 50) -> tokens [0, 13)
    assert annotation_tokens(0, 150, 30.0, 10.0, 4, 100) == (0, 13)
    assert annotation_tokens(150, 330, 30.0, 10.0, 4, 27) == (12, 27)


def straight_walk(start, end, frames, yaw):
    """root (frames, 3) (x, z, yaw): constant speed from start to end, facing `yaw` throughout."""
    alpha = np.linspace(0.0, 1.0, frames)[:, None]
    xz = np.asarray(start, float) * (1 - alpha) + np.asarray(end, float) * alpha
    return np.concatenate([xz, np.full((frames, 1), yaw)], axis=1)


def test_goal_of_a_straight_walk_is_its_displacement():
    # facing the walk (yaw = atan2(dx, dz)): the end is straight ahead, 5 m away, 10 s later at 10 fps
    start, end = np.array([1.0, 2.0]), np.array([4.0, 6.0])
    root = straight_walk(start, end, 101, np.arctan2(3.0, 4.0))
    np.testing.assert_allclose(span_goal(root, 0, 100, 10.0), [0.0, 5.0, 10.0], atol=1e-6)
    np.testing.assert_allclose(span_goal(root, 50, 100, 10.0), [0.0, 2.5, 5.0], atol=1e-6)
    # walking along +x while facing +z (yaw 0): the end lies 3 m to the body's left (x)
    sideways = straight_walk([0.0, 0.0], [3.0, 0.0], 31, 0.0)
    np.testing.assert_allclose(span_goal(sideways, 0, 30, 10.0), [3.0, 0.0, 3.0], atol=1e-6)
    np.testing.assert_allclose(span_goal(sideways, 0, 999, 10.0), [3.0, 0.0, 3.0], atol=1e-6)  # clamped
    assert is_navigation(root, 0, 100, True) and not is_navigation(root, 0, 100, False)
    assert not is_navigation(root, 0, 10, True)  # 0.5 m is not navigation


def test_chunk_started_inside_a_span_sees_the_true_preceding_tokens():
    codes = np.arange(100, 160)
    rng = np.random.default_rng(0)
    chunks = [draw_chunk(Span(10, 30, False), 10, 45, 20, 1.0, rng) for _ in range(200)]
    starts = {c.start for c in chunks}
    assert min(starts) > 10 and max(starts) < 45 and len(starts) > 20
    for c in chunks[:20]:
        assert c.end == min(c.start + 20, 45) and c.ends == (c.start + 20 >= 45)
        row = planner_row(codes, c, seq_len=40, window_tokens=20, codebook_size=K)
        context = codes[max(0, c.start - 19):c.start].tolist()
        assert row["tokens"][:len(context)].tolist() == context
        span = codes[c.start:c.end].tolist() + ([IDS["end"]] if c.ends else [])
        assert row["targets"][row["loss_mask"] > 0].tolist() == span
    unchanged = [draw_chunk(Span(10, 30, False), 10, 45, 20, 0.0, rng) for _ in range(20)]
    assert all(c == Span(10, 30, False) for c in unchanged)


def test_bos_rows_drop_the_context():
    codes = np.arange(10, 20)
    row = planner_row(codes, Span(6, 9, True), seq_len=8, window_tokens=4, codebook_size=K, bos=True)
    assert row["tokens"].tolist() == [IDS["bos"], 16, 17, 18] + [IDS["pad"]] * 4
    assert row["targets"][row["loss_mask"] > 0].tolist() == [16, 17, 18, IDS["end"]]


def test_oversampling_repeats_navigation_spans_reproducibly():
    indices, nav = np.arange(1000), np.arange(1000) % 4 == 0
    out = oversample(indices, nav, 3.0, seed=0)
    counts = np.bincount(out, minlength=1000)
    assert (counts[nav] == 3).all() and (counts[~nav] == 1).all()
    frac = oversample(indices, nav, 2.5, seed=0)
    counts = np.bincount(frac, minlength=1000)
    assert set(counts[nav]) == {2, 3} and abs(counts[nav].mean() - 2.5) < 0.1 and (counts[~nav] == 1).all()
    np.testing.assert_array_equal(frac, oversample(indices, nav, 2.5, seed=0))
    assert not np.array_equal(frac, oversample(indices, nav, 2.5, seed=1))
    np.testing.assert_array_equal(oversample(indices, nav, 1.0, seed=0), indices)


def test_planner_draw_settings_are_checked():
    from ml_collections import ConfigDict

    config = ConfigDict({"rows": {"p_bos": 0.2}})
    assert planner_data(config) == {"p_inner_start": 0.0, "p_bos": 0.2, "nav_weight": 1.0}
    for bad, match in (({"p_bos": 1.5}, "p_bos"), ({"nav_weight": 0.5}, "nav_weight"), ({"p_boss": 0.1}, "p_boss")):
        with pytest.raises(ScemosError, match=match):
            planner_data(ConfigDict({"rows": bad}))
