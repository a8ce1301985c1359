"""Best of N: each motion is generated as N candidates in one batch (the same start, text and scene,
their own samples) and the one a scene check prefers is kept (`choose`).

The check reads only what generation itself has, never an annotation of the scene: the goal the
planner was given at its last BEV capture (its goal head's estimate, or the caller's goal_targets),
the height map under the last token and that token's decoded features. A candidate that ends
sitting or lying still on a raised surface at that goal (steering.settled, the rule that ends an
instruction) beats every one that does not; among equals the one that ends nearest the goal wins,
and ties go to the first candidate. For a goal on the floor nothing settles and the nearest wins.
"""

from __future__ import annotations

import numpy as np

from scemos_jax.errors import ScemosError
from scemos_jax.generate import steering
from scemos_jax.skeleton import PELVIS

SETTLED_BONUS = 1e3  # metres: larger than any room, so a settled candidate always ranks first


def check_candidates(candidates: int, goal_input: bool, teacher_tokens) -> int:
    """`candidates` as a count >= 1, refused where there is nothing to choose by or between."""
    if isinstance(candidates, bool) or int(candidates) != candidates or int(candidates) < 1:
        raise ScemosError(f"candidates must be a whole number >= 1, got {candidates!r}")
    n = int(candidates)
    if n > 1 and not goal_input:
        raise ScemosError("candidates > 1 chooses by the planner's goal: this planner has no goal input "
                          "(model.goal_input is false); use candidates=1")
    if n > 1 and teacher_tokens is not None:
        raise ScemosError("candidates > 1 with teacher-forced tokens: every candidate would be the same motion")
    return n


def score(goal: np.ndarray, end: np.ndarray, last_token: np.ndarray, surface: float) -> float:
    """A candidate's score (higher is better): SETTLED_BONUS where it ends settled at `goal` (2,)
    world (x, z), minus the distance in metres from its last pelvis position `end` (2,) to the goal.
    last_token: the last token's frames (F, 263) in SI units; surface: the height under it (m)."""
    goal, end = np.asarray(goal, np.float64), np.asarray(end, np.float64)
    pose = np.array([[end[0], end[1], 0.0]])
    settled = steering.settled(np.asarray(last_token, np.float64)[None], np.array([surface], np.float64), pose,
                               goal[None], np.array([True]))[0]
    return (SETTLED_BONUS if settled else 0.0) - float(np.hypot(*(end - goal)))


def motion_score(motion, frames_per_token: int) -> float:
    """`score` of a GeneratedMotion (its last goal, last pelvis position, last token and map)."""
    if len(motion.goals) == 0:
        raise ScemosError("a candidate without a goal: candidates need a goal-input planner")
    surface = float(steering.surface_under(np.asarray(motion.heightmaps)[-1:])[0])
    end = np.asarray(motion.joints, np.float64)[-1, PELVIS, [0, 2]]
    return score(motion.goals[-1], end, np.asarray(motion.features, np.float64)[-frames_per_token:], surface)


def choose(motions: list, n: int, frames_per_token: int) -> list:
    """From len(motions) = B * n candidates (motion i's at rows i*n .. i*n + n - 1) the best of each
    motion, each with its `candidate` index and every candidate's `candidate_scores` (n,)."""
    if len(motions) % n:
        raise ScemosError(f"{len(motions)} candidates do not split into groups of {n}")
    out = []
    for i in range(0, len(motions), n):
        group = motions[i:i + n]
        scores = np.array([motion_score(m, frames_per_token) for m in group])
        best = int(np.argmax(scores))  # the first of equals
        chosen = group[best]
        chosen.candidate, chosen.candidate_scores = best, scores
        out.append(chosen)
    return out
