"""Scene metrics of one motion as (numerator, denominator) pairs, and the stratified summaries.

A row's value of each scene metric is a ratio of sums over its (case, seed) motions, so one
computation per motion serves Table 1 (all cases, the first seed), the strata (all seeds) and
their bootstrap intervals (`intervals.py`, resampling cases).
"""

from __future__ import annotations

import numpy as np

from scemos_jax.evaluate import intervals, metrics
from scemos_jax.evaluate.cases import STRATA

RATIO_METRICS = ("goal_reach", "on_target", "contact", "collision_share", "penetration_mean_cm")


def score_case(joints: np.ndarray, fps: float, inputs: dict, sdf) -> dict:
    """{metric: (num, den)} for RATIO_METRICS plus "penetration_max_cm" of one motion (T, 22, 3).

    inputs: {"goal", "contact", "on_target"}: the case's goal_spec / contact_spec / on_target_spec
    (each None when the case has none); sdf: the scene's VoxelSDF."""
    from scemos_jax.body.capsules import penetration_depth

    j = np.asarray(joints, np.float64)
    depth = penetration_depth(j, sdf)
    out = {"penetration_mean_cm": (float(depth.sum() * 100.0), len(j)),
           "penetration_max_cm": float(depth.max(initial=0.0) * 100.0),
           "collision_share": (int(metrics.colliding_frames(j, sdf, depth).sum()), len(j))}
    goal = inputs["goal"]
    out["goal_reach"] = (0, 0) if goal is None else (int(metrics.goal_reach([j], [goal])[0]), 1)
    target = inputs["on_target"]
    out["on_target"] = (0, 0) if target is None else (int(metrics.on_target_ok(j, target)), 1)
    touch = inputs["contact"]
    out["contact"] = (0, 0) if touch is None else metrics.contact_counts(j, fps, touch)
    return out


def pooled(scores: list[dict]) -> tuple[dict, dict]:
    """Table 1's scene metrics of one row: each ratio over all motions, the max of the maxima, and
    the counts (interaction frames, cases with a target, cases with an on-target rule)."""
    row = {m: intervals.point([s[m][0] for s in scores], [s[m][1] for s in scores]) for m in RATIO_METRICS}
    row["penetration_max_cm"] = max(s["penetration_max_cm"] for s in scores)
    counts = {"interaction_frames": sum(s["contact"][1] for s in scores),
              "goal_cases": sum(s["goal_reach"][1] for s in scores),
              "on_target_cases": sum(s["on_target"][1] for s in scores)}
    return row, counts


def _per_case(seeds: list[list[dict]], metric: str, keep: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) per kept case, summed over seeds; seeds: [seed][case] score dicts."""
    num = np.array([sum(run[i][metric][0] for run in seeds) for i in keep], np.float64)
    den = np.array([sum(run[i][metric][1] for run in seeds) for i in keep], np.float64)
    return num, den


def stratified(rows: dict[str, list[list[dict]]], strata: list[str], seed: int) -> dict:
    """{stratum: {"cases": n, "rows": {row: {"seeds": k, metric: {value, low, high, cases}}}}}.

    rows: {row name: [seed][case] score dicts}; strata: the stratum of each case."""
    out = {}
    for name in STRATA:
        keep = [i for i, s in enumerate(strata) if s == name]
        table = {}
        for row, seeds in rows.items():
            table[row] = {"seeds": len(seeds)}
            for m in RATIO_METRICS:
                table[row][m] = intervals.ratio_interval(*_per_case(seeds, m, keep), seed=seed)
        out[name] = {"cases": len(keep), "rows": table}
    return out


# The actions the on-target table groups, and the groups it adds: a seat or a bed reached and used.
ON_TARGET_GROUPS = {"sit": ("sit",), "lie": ("lie",), "sit or lie": ("sit", "lie"), "step_up": ("step_up",)}


def on_target_by_action(rows: dict[str, list[list[dict]]], strata: list[str], actions: list[str], seed: int,
                        stratum: str = "navigation") -> dict:
    """{group: {"cases": n, "rows": {row: on-target interval}}} over the cases of `stratum`, by the
    case's action (ON_TARGET_GROUPS; groups without a case left out): the strata pool the actions,
    and walking to a seat and sitting on it is another matter than stepping onto a platform."""
    out = {}
    for group, members in ON_TARGET_GROUPS.items():
        keep = [i for i, (s, a) in enumerate(zip(strata, actions)) if s == stratum and a in members]
        if keep:
            out[group] = {"cases": len(keep), "rows": {row: intervals.ratio_interval(*_per_case(seeds, "on_target", keep),
                                                                                     seed=seed)
                                                       for row, seeds in rows.items()}}
    return out


def paired(a: list[list[dict]], b: list[list[dict]], strata: list[str], seed: int) -> dict:
    """{stratum: {metric: {value, low, high, cases}}}: row a − row b, paired by case and seed (the
    same number of seeds on both sides, seed k of a with seed k of b), resampling cases."""
    if len(a) != len(b):
        raise ValueError(f"paired rows need the same seeds, got {len(a)} and {len(b)}")
    out = {}
    for name in STRATA:
        keep = [i for i, s in enumerate(strata) if s == name]
        out[name] = {m: intervals.paired_interval(*_per_case(a, m, keep), *_per_case(b, m, keep), seed=seed)
                     for m in RATIO_METRICS}
    return out


def goal_head_strata(head_xz, true_xz, chance_xz, strata: list[str], seed: int) -> dict:
    """{stratum: {"head_m", "chance_m", "head_minus_chance_m": {value, low, high, cases}}}: metres
    between the goal head's world estimate at a case's first capture (head_xz (n, 2)) and the true
    end (true_xz (n, 2)), against always guessing the train split's mean goal (chance_xz (n, 2),
    each in world at the case's start; None: not measured), paired by case."""
    true_xz = np.asarray(true_xz, np.float64)
    head = np.linalg.norm(np.asarray(head_xz, np.float64) - true_xz, axis=1)
    chance = None if chance_xz is None else np.linalg.norm(np.asarray(chance_xz, np.float64) - true_xz, axis=1)
    ones = np.ones(len(head))
    out = {}
    for name in STRATA:
        k = np.array([i for i, s in enumerate(strata) if s == name], np.int64)
        cell = {"head_m": intervals.ratio_interval(head[k], ones[k], seed=seed)}
        if chance is not None:
            cell["chance_m"] = intervals.ratio_interval(chance[k], ones[k], seed=seed)
            cell["head_minus_chance_m"] = intervals.paired_interval(head[k], ones[k], chance[k], ones[k], seed=seed)
        out[name] = cell
    return out
