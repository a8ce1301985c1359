"""Planner spans: context + span + END, masks, long annotations cut into windows."""

from __future__ import annotations

import numpy as np

from scemos_jax.data.planner_samples import Span, annotation_tokens, planner_row, special_ids, split_span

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
