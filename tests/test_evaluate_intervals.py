"""Bootstrap intervals on samples whose answer is known, and the strata built from case scores."""

from __future__ import annotations

import numpy as np
import pytest

from scemos_jax.evaluate import intervals
from scemos_jax.evaluate.case_scores import on_target_by_action, paired, pooled, stratified


def _successes(n, share):
    """n cases, exactly share·n of them successes: the sample mean is share, exactly."""
    k = int(round(n * share))
    return np.r_[np.ones(k), np.zeros(n - k)], np.ones(n)


def test_interval_contains_the_sample_mean_and_narrows_with_n():
    small = intervals.ratio_interval(*_successes(100, 0.3), seed=0)
    large = intervals.ratio_interval(*_successes(1600, 0.3), seed=0)
    for cell in (small, large):
        assert cell["value"] == pytest.approx(0.3) and cell["low"] < 0.3 < cell["high"]
    # the width shrinks as 1/√n: 16× the cases, a quarter of the width (binomial: ±1.96·√(p(1−p)/n))
    width = lambda c: c["high"] - c["low"]
    assert width(small) == pytest.approx(2 * 1.96 * np.sqrt(0.21 / 100), rel=0.15)
    assert width(large) == pytest.approx(width(small) / 4, rel=0.2)
    assert small["cases"] == 100


def test_interval_covers_the_true_mean_about_95_percent_of_the_time():
    rng = np.random.default_rng(1)
    hits = 0
    for trial in range(200):  # samples of 80 Bernoulli(0.3) cases
        num = (rng.random(80) < 0.3).astype(float)
        cell = intervals.ratio_interval(num, np.ones(80), seed=trial, draws=500)
        hits += cell["low"] <= 0.3 <= cell["high"]
    assert 0.88 <= hits / 200 <= 0.99


def test_ratio_of_sums_weights_cases_by_their_denominator():
    # contact-like: case 0 has 9 of 10 frames touching, case 1 has 0 of 90: pooled 9/100, not 0.45
    cell = intervals.ratio_interval([9, 0], [10, 90], seed=0)
    assert cell["value"] == pytest.approx(0.09)
    assert intervals.ratio_interval([0, 0], [0, 0])["value"] is None  # nothing to measure
    assert intervals.ratio_interval([], [])["value"] is None


def test_paired_difference_is_tighter_than_the_two_intervals():
    rng = np.random.default_rng(0)
    base = (rng.random(200) < 0.5).astype(float)   # which cases are easy: shared by both methods
    better = base.copy()
    better[np.flatnonzero(base == 0)[:20]] = 1.0   # method a also solves 20 more cases: +0.1
    ones = np.ones(200)
    diff = intervals.paired_interval(better, ones, base, ones, seed=0)
    assert diff["value"] == pytest.approx(0.1)
    assert 0.0 < diff["low"] < 0.1 < diff["high"]  # the pairing shows it; the rows' intervals overlap
    a, b = intervals.ratio_interval(better, ones, seed=0), intervals.ratio_interval(base, ones, seed=0)
    assert a["low"] < b["high"]
    same = intervals.paired_interval(base, ones, base, ones, seed=0)
    assert same["value"] == same["low"] == same["high"] == 0.0


def _score(goal, frames=10, colliding=0):
    return {"goal_reach": (goal, 1), "on_target": (0, 0), "contact": (0, 0), "collision_share": (colliding, frames),
            "penetration_mean_cm": (0.5 * frames, frames), "penetration_max_cm": 1.0}


def test_strata_keep_their_cases_and_pool_the_seeds():
    strata = ["navigation", "navigation", "at target", "in place"]
    seed0 = [_score(1), _score(0), _score(1, colliding=5), _score(0)]
    seed1 = [_score(1), _score(1), _score(1), _score(0)]
    shuffled = [[_score(0)] * 4, [_score(0)] * 4]
    table = stratified({"SceMoS": [seed0, seed1], "shuffled": shuffled}, strata, seed=0)
    nav = table["navigation"]
    assert nav["cases"] == 2 and nav["rows"]["SceMoS"]["seeds"] == 2
    assert nav["rows"]["SceMoS"]["goal_reach"]["value"] == pytest.approx(3 / 4)  # 3 of 4 (case, seed) motions
    assert table["at target"]["rows"]["SceMoS"]["collision_share"]["value"] == pytest.approx(5 / 20)
    assert table["in place"]["rows"]["SceMoS"]["on_target"]["value"] is None
    diff = paired([seed0, seed1], shuffled, strata, seed=0)
    assert diff["navigation"]["goal_reach"]["value"] == pytest.approx(3 / 4)
    with pytest.raises(ValueError, match="same seeds"):
        paired([seed0], shuffled, strata, seed=0)
    row, counts = pooled(seed0)
    assert row["goal_reach"] == pytest.approx(0.5) and row["penetration_mean_cm"] == pytest.approx(0.5)
    assert row["penetration_max_cm"] == 1.0 and counts["goal_cases"] == 4 and counts["on_target_cases"] == 0


def test_on_target_by_action_groups_the_navigation_cases_and_pools_sit_with_lie():
    strata = ["navigation", "navigation", "navigation", "at target"]
    actions = ["sit", "lie", "step_up", "sit"]

    def on(ok):
        return {**_score(1), "on_target": (ok, 1)}

    seed0, seed1 = [on(1), on(0), on(1), on(1)], [on(0), on(0), on(1), on(1)]
    table = on_target_by_action({"SceMoS": [seed0, seed1]}, strata, actions, seed=0)
    assert list(table) == ["sit", "lie", "sit or lie", "step_up"]
    assert table["sit"]["cases"] == 1 and table["sit or lie"]["cases"] == 2  # the at-target sit is not counted
    assert table["sit"]["rows"]["SceMoS"]["value"] == pytest.approx(1 / 2)  # 1 of 2 seeds
    assert table["sit or lie"]["rows"]["SceMoS"]["value"] == pytest.approx(1 / 4)
    assert table["step_up"]["rows"]["SceMoS"]["value"] == 1.0
