"""Goal steering (generate/steering.py): each code's root motion measured from reconstructions, the
bias toward the goal, and the loop applying it to the motion's own pose and latest goal."""

from __future__ import annotations

import dataclasses
import pathlib
import sys

import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import generate_workdir as gw  # noqa: E402
from test_generate import floor  # noqa: E402

from scemos_jax.errors import ScemosError  # noqa: E402
from scemos_jax.generate import generate, load_models, steering  # noqa: E402

FPS = 10.0


def _token(yaw_rate: float, left: float, forward: float, frames: int = 4) -> np.ndarray:
    """Root channels (SI: features[..., :3]) of one token with constant velocities (rad/s, m/s)."""
    return np.tile([yaw_rate, left, forward], (frames, 1)).astype(np.float64)


def test_code_motion_integrates_each_codes_tokens_and_averages_them():
    recon = np.stack([_token(0, 0, 1.0), _token(0, 0, 2.0), _token(0, 0.5, 0), _token(np.pi, 0, 0)])
    table = steering.code_motion(np.array([0, 0, 1, 3]), recon, FPS, codebook_size=4)
    np.testing.assert_allclose(table[0], [0, 0.6, 0], atol=1e-6)  # (0.4 + 0.8) / 2 forward
    np.testing.assert_allclose(table[1], [0.2, 0, 0], atol=1e-6)  # 4 frames x 0.05 m to the left
    np.testing.assert_allclose(table[2], [0, 0, 0], atol=1e-6)  # never seen: no motion
    np.testing.assert_allclose(table[3], [0, 0, 0.4 * np.pi], atol=1e-6)  # 4 frames x pi/10
    with pytest.raises(ValueError, match="disagree"):
        steering.code_motion(np.array([0]), recon, FPS, codebook_size=4)


# codes: 0 forward 0.4 m, 1 backward, 2 left 0.4 m, 3 right, 4 turn left on the spot, 5 still
TABLE = np.array([[0, 0.4, 0], [0, -0.4, 0], [0.4, 0, 0], [-0.4, 0, 0], [0, 0, 0.5], [0, 0, 0]], np.float32)


def test_the_bias_favours_codes_that_bring_the_body_nearer():
    pose = np.array([[0.0, 0.0, 0.0]])  # yaw 0 faces +z; its left is +x
    ahead = steering.logit_bias(pose, np.array([[0.0, 3.0]]), TABLE, 1.0, 0.4)[0]
    assert ahead.shape == (7,) and ahead[6] == 0  # END is never biased
    assert ahead[0] > 0 > ahead[1] and ahead[0] == ahead.max()
    np.testing.assert_allclose(ahead[5], 0, atol=1e-9)  # standing still saves nothing
    left = steering.logit_bias(pose, np.array([[3.0, 0.0]]), TABLE, 1.0, 0.4)[0]
    assert left[2] == left.max() and left[3] == left.min() and left[4] > 0  # turning toward it helps too
    np.testing.assert_allclose(steering.logit_bias(pose, np.array([[3.0, 0.0]]), TABLE, 4.0, 0.4)[0], 4 * left,
                               rtol=1e-6)
    assert not steering.logit_bias(pose, np.array([[0.1, 0.2]]), TABLE, 1.0, 0.4).any()  # within NEAR: the planner alone
    # another pose: the table is applied in that pose's own frame
    turned = steering.logit_bias(np.array([[5.0, 5.0, np.pi / 2]]), np.array([[8.0, 5.0]]), TABLE, 1.0, 0.4)[0]
    assert turned[0] == turned.max()  # yaw pi/2 faces +x, where the goal is


def _map_with_block(height: float, x0: float, x1: float, z0: float, z1: float, grid: int = 40, radius: float = 1.0):
    """A yaw-0 map around a goal at the origin: floor, and one block of `height` over x in [x0, x1],
    z in [z0, z1] (columns run along +x, rows along +z)."""
    from scemos_jax.scene.heightmap import cell_offsets

    off = cell_offsets(grid, radius)
    z, x = np.meshgrid(off, off, indexing="ij")
    block = (x >= x0) & (x <= x1) & (z >= z0) & (z <= z1)
    return np.where(block, height, 0.0)[None].astype(np.float32), off


def test_a_seat_goal_is_approached_from_the_floor_beside_it_and_a_step_goal_directly():
    goal = np.array([[2.0, 3.0]])
    # a seat 0.45 m high whose front edge is 0.2 m in +z of the goal, its back 0.9 m behind it
    seat, off = _map_with_block(0.45, -1.0, 1.0, -0.9, 0.2)
    point = steering.approach_point(goal, seat, off)[0]
    np.testing.assert_allclose(point[0], 2.0, atol=0.03)  # straight in front of the goal
    assert 3.0 + 0.2 + steering.CLEARANCE - 0.03 <= point[1] <= 3.0 + 0.2 + steering.CLEARANCE + 0.08
    step, off = _map_with_block(0.2, -1.0, 1.0, -0.9, 0.2)  # a platform: walked onto
    np.testing.assert_array_equal(steering.approach_point(goal, step, off), goal)
    full, off = _map_with_block(0.45, -1.0, 1.0, -1.0, 1.0)  # no floor in view: the goal itself
    np.testing.assert_array_equal(steering.approach_point(goal, full, off), goal)


def test_steering_leads_to_the_approach_point_until_the_body_is_about_as_near_the_goal():
    goal, point = np.array([[0.0, 0.0], [0.0, 0.0]]), np.array([[0.0, 0.5], [0.0, 0.5]])
    poses = np.array([[0.0, 3.0, 0.0], [0.0, 0.7, 0.0]])  # 3 m from the goal; 0.7 m (< 0.5 + SWITCH)
    np.testing.assert_array_equal(steering.lead(poses, goal, point), [[0.0, 0.5], [0.0, 0.0]])


def test_no_bias_near_the_goal_even_while_steering_toward_its_approach_point():
    pose = np.array([[0.0, 0.0, 0.0]])
    far_point = np.array([[0.0, 3.0]])
    assert steering.logit_bias(pose, far_point, TABLE, 1.0, 0.4).any()
    assert not steering.logit_bias(pose, far_point, TABLE, 1.0, 0.4, also_near=np.array([[0.1, 0.1]])).any()


def _seated_token(root_y: float, ankle_below: float, sink: float = 0.0, frames: int = 4) -> np.ndarray:
    """(1, frames, 263) SI features: the root at root_y (sinking by `sink` over the token), both
    ankles `ankle_below` m under it."""
    from scemos_jax.motion.layout import FEATURE_DIM, RIC, ROOT_HEIGHT
    from scemos_jax.skeleton import LEFT_FOOT, RIGHT_FOOT

    f = np.zeros((1, frames, FEATURE_DIM))
    f[0, :, ROOT_HEIGHT.start] = root_y - np.linspace(0.0, sink, frames)
    for ankle in (LEFT_FOOT[0], RIGHT_FOOT[0]):
        f[0, :, RIC.start + 3 * (ankle - 1) + 1] = -ankle_below
    return f


def test_a_body_sitting_still_on_a_raised_surface_at_its_goal_has_settled():
    goal, at_goal, yes = np.zeros((1, 2)), np.array([[0.1, 0.2, 0.0]]), np.array([True])

    def settled(frames, surface=0.45, pose=at_goal, raised=yes):
        return bool(steering.settled(frames, np.array([surface]), pose, goal, raised)[0])

    seated = _seated_token(0.60, 0.50)  # pelvis 0.15 m above a 0.45 m seat, feet on the floor
    assert settled(seated)
    assert not settled(_seated_token(0.95, 0.88))  # standing (on the seat, even)
    assert not settled(seated, surface=0.1)  # on a step or the floor, not a seat
    assert not settled(seated, surface=0.2)  # the pelvis 0.4 m above what is under it
    assert not settled(_seated_token(0.60, 0.50, sink=0.1))  # still sitting down
    assert not settled(seated, pose=np.array([[0.0, steering.ARRIVED + 0.1, 0.0]]))  # on another seat
    assert not settled(seated, raised=np.array([False]))  # a goal on the floor: steering did not lead it there


def test_a_settled_motion_ends_its_instruction_and_the_others_go_on_as_they_were(models, monkeypatch):
    _, table = models
    scenes, starts = [floor(), floor()], np.array([[4.0, 4.0], [3.0, 3.0]])
    kw = dict(frames=80, seed=0, cfg_scale=2.0, greedy=True, refine=False, steer=1e-3,
              goal_targets=np.array([[6.0, 4.0], [3.0, 6.0]]))
    texts = ["sit on the sofa", "walk to the sofa"]
    free = generate(table, scenes, texts, starts, [0.0, 0.0], settle=False, **kw)
    # motion 0 counts as settled from its first token on: the loop ends it after SETTLE_TOKENS tokens
    monkeypatch.setattr(steering, "settled", lambda frames, *a: np.array([True, False])[:len(frames)])
    ended = generate(table, scenes, texts, starts, [0.0, 0.0], **kw)
    assert len(ended[0].tokens) == steering.SETTLE_TOKENS < len(free[0].tokens)
    np.testing.assert_array_equal(ended[0].tokens, free[0].tokens[:steering.SETTLE_TOKENS])
    # the other motion's context is not cut to the ended one's few tokens at the next BEV capture
    np.testing.assert_array_equal(ended[1].tokens, free[1].tokens)
    again = generate(table, scenes, texts, starts, [0.0, 0.0], settle=False, **kw)
    np.testing.assert_array_equal(again[0].tokens, free[0].tokens)  # the switch turns it off


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    w = gw.write_tiny_workdir(tmp_path_factory.mktemp("steer") / "W", planner_overrides=gw.GOAL_PLANNER)
    m = load_models(w, text_encoder=gw.HashedTextEncoder())
    assert m.code_motion is None  # no tokenize stage: steering is off by default
    table = np.zeros((m.codebook_size, 3), np.float32)
    table[7] = (0.0, 0.4, 0.0)  # forward
    table[9] = (0.4, 0.0, 0.0)  # to the left
    table[11] = (-0.4, 0.0, 0.0)  # to the right
    return m, dataclasses.replace(m, code_motion=table)


def _run(m, goal, steer, yaw=0.0, **kw):
    args = dict(frames=40, seed=0, cfg_scale=2.0, greedy=True, stop_at_end=False, refine=False,
                goal_targets=np.array([goal]), steer=steer)
    [out] = generate(m, [floor()], ["walk to the sofa"], np.array([[4.0, 4.0]]), [yaw], **{**args, **kw})
    return out


def test_the_loop_steers_each_token_toward_the_given_goal(models):
    plain, table = models
    # A strength far above the random planner's logit range decides every greedy token: the code
    # whose move lowers the time to the goal most, from the motion's own pose.
    # (The first token only: later poses depend on what the random decoder makes of it.)
    assert _run(table, [6.5, 4.0], 1e5).tokens[0] == 9  # the goal on the body's left (+x at yaw 0)
    assert _run(table, [1.5, 4.0], 1e5).tokens[0] == 11  # on its right
    assert _run(table, [4.0, 7.0], 1e5).tokens[0] == 7  # ahead
    assert _run(table, [4.0, 7.0], 1e5, yaw=np.pi / 2).tokens[0] == 11  # facing +x, +z is on the right
    # strength 0: the planner alone, token for token
    np.testing.assert_array_equal(_run(table, [6.5, 4.0], 0.0).tokens, _run(plain, [6.5, 4.0], 0.0).tokens)


def test_steering_needs_a_goal_input_and_the_table(models):
    plain, _ = models
    with pytest.raises(ScemosError, match="code motion table"):
        _run(plain, [6.5, 4.0], 5.0)
    with pytest.raises(ScemosError, match="steer must be"):
        _run(plain, [6.5, 4.0], -1.0)


def test_with_steering_the_decoded_root_is_kept_and_the_evaluation_scores_both(models):
    from ml_collections import ConfigDict

    from scemos_jax.evaluate import runner
    from scemos_jax.generate.api import default_refine

    plain, table = models
    assert default_refine(0.0) and not default_refine(5.0)
    steered = _run(table, [6.5, 4.0], 5.0, refine=None)
    np.testing.assert_array_equal(steered.joints, steered.unrefined_joints)  # the root steering chose
    unsteered = _run(plain, [6.5, 4.0], 0.0, refine=None)
    assert not np.allclose(unsteered.joints, unsteered.unrefined_joints, atol=1e-3)  # the refiner's root
    # the evaluation's SceMoS row takes the default root, its twin row the other one
    ds = type("Scenes", (), {"scene": lambda self, sid: floor()})()
    case = {"scene": "a", "start": [4.0, 4.0], "yaw": 0.0, "frames": 40, "seed": 0, "instructions": ["walk to the sofa"]}
    gen_cfg = ConfigDict({"batch": 1, "cfg_scale": 2.0, "temperature": 1.0, "top_k": 0, "greedy": True,
                          "bev_every": 0, "steer": 5.0})
    other = []
    [main] = runner.generate_cases(table, ds, [case], gen_cfg, progress=False, other_root=other, goals=[[6.5, 4.0]])
    both = _run(table, [6.5, 4.0], 5.0, refine=True, stop_at_end=True)
    np.testing.assert_allclose(main, both.unrefined_joints[:40], atol=1e-6)
    np.testing.assert_allclose(other[0], both.joints[:40], atol=1e-6)



def write_tokens(w: pathlib.Path) -> None:
    """A tokens folder for W's tokenizer as `scemos tokenize` writes it: code 3 steps 0.4 m forward,
    code 5 turns 0.2 rad, code 7 only in a test sequence (which must be left out)."""
    import json

    from scemos_jax.motion.normalize import load_stats
    from scemos_jax.train.tokens import tokens_dir

    stats = load_stats(w / "stats.npz")
    folder = pathlib.Path(tokens_dir(str(w / "tokenizer")))
    folder.mkdir(parents=True)
    si = np.concatenate([_token(0, 0, 1.0), _token(0, 0, 1.0), _token(0.5, 0, 0), _token(0, 2.0, 0)])
    full = np.tile(np.asarray(stats.mean, np.float64), (len(si), 1))
    full[:, :3] = si
    np.save(folder / "codes.npy", np.array([3, 3, 5, 7], np.int32))
    np.save(folder / "recon.npy", ((full - stats.mean) / stats.std).astype(np.float32))
    seqs = [{"id": "a", "split": "train", "token_offset": 0, "num_tokens": 3, "frame_offset": 0},
            {"id": "b", "split": "test", "token_offset": 3, "num_tokens": 1, "frame_offset": 12}]
    codebook = json.loads((w / "tokenizer" / "config.json").read_text())["model"]["codebook_size"]
    (folder / "meta.json").write_text(json.dumps({"codebook_size": codebook, "sequences": seqs}))


def check_table(table) -> None:
    np.testing.assert_allclose(table[3], [0, 0.4, 0], atol=1e-4)
    np.testing.assert_allclose(table[5], [0, 0, 0.2], atol=1e-4)
    np.testing.assert_allclose(table[7], 0, atol=1e-9)  # only in the test split: not measured


def test_the_table_is_measured_on_the_train_split_of_the_tokens_folder(tmp_path):
    w = gw.write_tiny_workdir(tmp_path / "W", planner_overrides=gw.GOAL_PLANNER)
    assert load_models(w, text_encoder=gw.HashedTextEncoder()).code_motion is None
    write_tokens(w)
    check_table(load_models(w, text_encoder=gw.HashedTextEncoder()).code_motion)
