"""Best of N (generate/candidates.py): the scene check's score, the choice per motion, the refusals,
and `generate(candidates=N)` keeping one of the very motions the N-fold batch gives."""

from __future__ import annotations

import pathlib
import sys
import types

import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from test_generate import floor  # noqa: E402
from test_steering import _seated_token, models  # noqa: E402,F401  (the module-scoped goal-input models)

from scemos_jax.errors import ScemosError  # noqa: E402
from scemos_jax.generate import candidates, generate  # noqa: E402
from scemos_jax.skeleton import PELVIS  # noqa: E402

SEATED, STANDING = _seated_token(0.60, 0.50)[0], _seated_token(0.95, 0.88)[0]


def test_a_candidate_settled_at_its_goal_outranks_any_nearer_one_that_is_not():
    goal = np.zeros(2)
    seated = candidates.score(goal, np.array([0.4, 0.0]), SEATED, surface=0.45)
    standing_nearer = candidates.score(goal, np.array([0.05, 0.0]), STANDING, surface=0.45)
    assert seated > standing_nearer
    assert seated == pytest.approx(candidates.SETTLED_BONUS - 0.4)
    assert standing_nearer == pytest.approx(-0.05)
    # seated on the floor or on a low step is not settled on a seat: distance alone decides
    assert candidates.score(goal, np.array([0.4, 0.0]), SEATED, surface=0.1) == pytest.approx(-0.4)
    # seated on a seat too far from the goal: another seat
    assert candidates.score(goal, np.array([0.8, 0.0]), SEATED, surface=0.45) == pytest.approx(-0.8)


def _motion(end_x: float, token: np.ndarray, surface: float) -> types.SimpleNamespace:
    """The fields of a GeneratedMotion that the score reads: two captures, two tokens."""
    joints = np.zeros((8, 22, 3))
    joints[-1, PELVIS] = (end_x, 0.6, 0.0)
    return types.SimpleNamespace(goals=np.array([[9.0, 9.0], [0.0, 0.0]]), joints=joints,
                                 features=np.concatenate([token, token]), heightmaps=np.full((2, 4, 4), surface))


def test_choose_keeps_the_best_of_each_group_and_the_first_of_equals():
    far, near, seated = _motion(1.0, STANDING, 0.0), _motion(0.2, STANDING, 0.0), _motion(0.3, SEATED, 0.45)
    twin = _motion(0.2, STANDING, 0.0)
    # the last goal counts (the goals' first row is far away), the last token, the last map
    kept = candidates.choose([far, near, seated, far, near, twin], 3, frames_per_token=4)
    assert kept[0] is seated and kept[0].candidate == 2
    np.testing.assert_allclose(kept[0].candidate_scores, [-1.0, -0.2, candidates.SETTLED_BONUS - 0.3])
    assert kept[1] is near and kept[1].candidate == 1  # near and its twin tie: the first
    with pytest.raises(ScemosError, match="groups of 3"):
        candidates.choose([far, near], 3, frames_per_token=4)


@pytest.mark.parametrize("bad", [0, -2, 1.5, True, "3"])
def test_the_count_must_be_a_whole_number_of_at_least_one(bad):
    with pytest.raises(ScemosError, match="whole number"):
        candidates.check_candidates(bad, True, None)


def test_nothing_to_choose_by_or_between_is_refused():
    assert candidates.check_candidates(1, False, None) == 1  # one sample needs no goal
    with pytest.raises(ScemosError, match="no goal input"):
        candidates.check_candidates(2, False, None)
    with pytest.raises(ScemosError, match="teacher-forced"):
        candidates.check_candidates(2, True, np.zeros((1, 4), np.int32))


def test_generate_keeps_one_of_the_motions_its_batch_of_candidates_gives(models):
    _, m = models
    kw = dict(frames=24, seed=3, cfg_scale=2.0, refine=False, stop_at_end=False, steer=5.0, goal_targets=np.array([[6.0, 4.0]]))
    starts, yaws = np.array([[4.0, 4.0]]), [0.5]
    [kept] = generate(m, [floor()], ["walk to the sofa"], starts, yaws, candidates=3, **kw)
    scene = floor()
    batch = generate(m, [scene] * 3, ["walk to the sofa"] * 3, np.repeat(starts, 3, 0), yaws * 3,
                     **{**kw, "goal_targets": np.repeat(kw["goal_targets"], 3, 0)})
    scores = [candidates.motion_score(x, int(m.tokenizer.frames_per_token)) for x in batch]
    np.testing.assert_array_equal(kept.candidate_scores, scores)
    assert kept.candidate == int(np.argmax(scores))
    np.testing.assert_array_equal(kept.joints, batch[kept.candidate].joints)
    assert len({x.joints.tobytes() for x in batch}) == 3  # three samples, not one motion thrice
    [single] = generate(m, [floor()], ["walk to the sofa"], starts, yaws, **kw)
    assert single.candidate == 0 and single.candidate_scores is None
