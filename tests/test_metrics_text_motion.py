"""The text-to-motion metric set on constructed embeddings whose answers are known."""

from __future__ import annotations

import numpy as np
import pytest

from scemos_jax.evaluate import text_motion


def test_perfectly_matched_pairs_retrieve_their_own_text():
    m = np.random.default_rng(0).normal(size=(64, 8)) * 10.0
    scores = text_motion.r_precision(m, m.copy())
    assert scores == {"top1": 1.0, "top2": 1.0, "top3": 1.0}
    assert text_motion.mm_dist(m, m) == 0.0


def test_unrelated_texts_retrieve_at_chance():
    rng = np.random.default_rng(1)
    m, t = rng.normal(size=(3200, 4)), rng.normal(size=(3200, 4))
    scores = text_motion.r_precision(m, t, seed=3)
    # Own text at a uniformly random rank among 32: top-k = k / 32.
    for k in (1, 2, 3):
        assert scores[f"top{k}"] == pytest.approx(k / 32, abs=0.012)


def test_r_precision_counts_ranks_exactly():
    # Three pairs on a line: motion i sits at i, text i at i + offsets. Pool of all three.
    m = np.array([[0.0], [10.0], [20.0]])
    t = np.array([[0.0], [21.0], [9.0]])
    scores = text_motion.r_precision(m, t, pool=3)
    # motion 0: own text 0 away -> rank 0. motion 1: own 11 away, texts 0 (10) and 2 (1) nearer -> rank 2.
    # motion 2: own 11 away, text 1 (1) nearer -> rank 1.
    assert scores == {"top1": pytest.approx(1 / 3), "top2": pytest.approx(2 / 3), "top3": 1.0}


def test_mm_dist_is_the_mean_pair_distance():
    m = np.zeros((2, 2))
    t = np.array([[3.0, 4.0], [0.0, 1.0]])
    assert text_motion.mm_dist(m, t) == pytest.approx(3.0)


def test_multimodality_of_two_points_per_text():
    groups = [np.array([[0.0, 0.0], [3.0, 4.0]]), np.array([[1.0, 1.0], [1.0, 2.0]])]
    # Each drawn pair is the group's two distinct samples: distances 5 and 1, equally many.
    assert text_motion.multimodality(groups, pairs=10) == pytest.approx(3.0)
    with pytest.raises(ValueError):
        text_motion.multimodality([np.zeros((1, 2))])


def test_shape_mismatch_is_refused():
    with pytest.raises(ValueError, match="paired"):
        text_motion.r_precision(np.zeros((4, 3)), np.zeros((5, 3)))
