"""Generation and evaluation with a goal-input planner (tiny, random weights, written by the real
checkpoint code): the goal reaches the planner's conditional rows only, it is turned into the
current pose's body frame at every BEV capture (span_goal's convention), the goal head reads each
capture's own BEV, the world goals are recorded, and the evaluation builds the oracle-goal row."""

from __future__ import annotations

import dataclasses
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import generate_workdir as gw  # noqa: E402
from test_generate import floor  # noqa: E402

from scemos_jax.features.planner_samples import span_goal  # noqa: E402
from scemos_jax.errors import ScemosError  # noqa: E402
from scemos_jax.generate import Ablations, generate, goals, load_models, sensing  # noqa: E402
from scemos_jax.generate.sampling import guided_logits  # noqa: E402

FRAMES = 40  # 10 tokens: two BEV captures of the tiny planner (data.bev_stride = 5)
TEXT = "walk to the sofa"
START, YAW = np.array([4.0, 4.0]), 0.3
TARGETS = np.array([[1.0, 1.5]]), np.array([[6.5, 7.0]])


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return gw.write_tiny_workdir(tmp_path_factory.mktemp("goal") / "W", planner_overrides=gw.GOAL_PLANNER)


@pytest.fixture(scope="module")
def models(workdir):
    m = load_models(workdir, text_encoder=gw.HashedTextEncoder())
    assert m.planner.goal_input and m.planner.predict_goal and m.bev_view == "overhead" and m.bev_every == 5
    return m


@pytest.fixture(scope="module")
def room():
    return floor(boxes=[(1.0, 1.0, 0.4, 0.5)])


def run(models, scene, **kw):
    args = dict(frames=FRAMES, seed=0, cfg_scale=2.0, greedy=True, stop_at_end=False, refine=False)
    args.update(kw)
    [m] = generate(models, [scene], [TEXT], START[None], [YAW], **args)
    return m


def _first_chunk_logits(models, room, motion, goal_lf, drop: bool) -> np.ndarray:
    """Cache-free planner logits of the first chunk ([BOS, z_0..z_3] after [text | BEV | goal])."""
    from scemos_jax.scene.bev import make_bev_renderer

    image = make_bev_renderer(room, models.bev_view, size=models.bev_size, ceiling_cut=models.ceiling_cut,
                              extent=models.bev_extent).render(START, YAW, seed=0)
    text, mask = models.text_encoder.encode([TEXT], max_length=models.text_len)
    seq = np.concatenate([[models.codebook_size + 2], motion.tokens[:models.bev_every - 1]])[None].astype(np.int32)
    d = jnp.asarray([drop])
    if "f" not in _FORWARD:
        _FORWARD["f"] = jax.jit(lambda p, *a: models.planner.apply(p, *a[:-1], goal_xz=a[-1]))
    out = _FORWARD["f"]({"params": models.planner_params}, jnp.asarray(seq), jnp.asarray(text), jnp.asarray(mask),
                        jnp.asarray(image[None]), d, d, jnp.asarray(goal_lf, jnp.float32))
    return np.asarray(out)[0]


_FORWARD = {}


def test_body_frame_goals_follow_span_goal(models):
    rng = np.random.default_rng(0)
    pose = np.c_[rng.uniform(0, 8, (6, 2)), rng.uniform(-np.pi, np.pi, 6)]
    xz = rng.uniform(0, 8, (6, 2))
    body = goals.body_from_world(pose, xz)
    for i in range(6):
        root = np.array([pose[i], [xz[i, 0], xz[i, 1], 0.0]])
        np.testing.assert_allclose(body[i], span_goal(root, 0, 1, models.fps)[:2], atol=1e-5)
    np.testing.assert_allclose(goals.world_from_body(pose, body), xz, atol=1e-12)


def test_the_oracle_goal_reaches_the_conditional_rows_only(models, room):
    near, far = (run(models, room, goal_targets=t) for t in TARGETS)
    k, n = models.codebook_size, models.bev_every
    lf = [goals.body_from_world(np.array([[*START, YAW]]), t) for t in TARGETS]
    cond = [_first_chunk_logits(models, room, near, g, False) for g in lf]
    uncond = [_first_chunk_logits(models, room, near, g, True) for g in lf]
    # The greedy guided tokens are those of the forward pass given this target's body-frame goal.
    guided = np.asarray(guided_logits(jnp.asarray(cond[0]), jnp.asarray(uncond[0]), 2.0))
    np.testing.assert_array_equal(near.tokens[:n], guided[:, :k].argmax(-1))
    assert np.abs(cond[0] - cond[1]).max() > 1e-3  # the goal moves the conditional logits ...
    np.testing.assert_allclose(uncond[0], uncond[1], atol=1e-6)  # ... and is dropped with the BEV
    wrong = np.asarray(guided_logits(jnp.asarray(cond[1]), jnp.asarray(uncond[1]), 2.0))
    assert not np.array_equal(near.tokens[:n], wrong[:, :k].argmax(-1))  # another goal would be caught
    guided_far = np.asarray(guided_logits(jnp.asarray(_first_chunk_logits(models, room, far, lf[1], False)),
                                          jnp.asarray(_first_chunk_logits(models, room, far, lf[1], True)), 2.0))
    np.testing.assert_array_equal(far.tokens[:n], guided_far[:, :k].argmax(-1))
    # the planner re-running its prefix per token (no cache) is given the same goal
    np.testing.assert_array_equal(run(models, room, goal_targets=TARGETS[0], ablations=Ablations(no_cache=True)).tokens, near.tokens)


def test_each_capture_gets_the_goal_in_the_current_body_frame(models, room, monkeypatch):
    seen = []
    real = goals.capture_goal

    def spy(pose, targets, estimate):
        out = real(pose, targets, estimate)
        seen.append((np.array(pose), out[0]))
        return out

    monkeypatch.setattr(goals, "capture_goal", spy)
    m = run(models, room, goal_targets=TARGETS[0])
    assert len(seen) == 2 and list(m.goal_frames) == [0, 4 * models.bev_every]
    for (pose, body), token in zip(seen, (0, models.bev_every)):
        np.testing.assert_allclose(pose[0], m.map_poses[token], atol=1e-9)  # the pose this chunk starts at
        root = np.array([pose[0], [*TARGETS[0][0], 0.0]])
        np.testing.assert_allclose(body[0], span_goal(root, 0, 1, models.fps)[:2], atol=1e-5)
    assert np.abs(seen[1][0] - seen[0][0]).max() > 1e-3  # the motion moved: a stale frame would be caught
    np.testing.assert_allclose(m.goals, np.repeat(TARGETS[0], 2, axis=0), atol=1e-12)  # recorded in world


def test_the_goal_head_reads_each_captures_own_bev(models, room, monkeypatch):
    other = floor(size=5.0, boxes=[(1.5, 1.5, 1.0, 1.5), (1.0, 4.0, 0.5, 1.2)])
    captures = []
    render = sensing.BevRenderers.render

    def spy(self, scene_index, xz, yaw, seed=0):
        image = render(self, scene_index, xz, yaw, seed)
        captures.append((self.scenes[scene_index], np.r_[xz, yaw], image))
        return image

    monkeypatch.setattr(sensing.BevRenderers, "render", spy)
    m = run(models, room, ablations=Ablations(bev_scenes=[other]))  # the shuffled-BEV row: the head reads the other room
    assert len(captures) == 2 and all(scene is other for scene, _, _ in captures)
    text, mask = models.text_encoder.encode([TEXT], max_length=models.text_len)
    locate = jax.jit(lambda p, t, k, v: models.planner.apply({"params": p}, t, k, v, method="locate"))
    for (_, pose, image), goal in zip(captures, m.goals):
        est = np.asarray(locate(models.planner_params, text, mask, image[None]))[:, :2]
        np.testing.assert_allclose(goal, goals.world_from_body(pose[None], est)[0], atol=1e-5)


def test_goal_errors_name_what_is_missing(models, room):
    headless = dataclasses.replace(models, planner=models.planner.clone(predict_goal=False))
    with pytest.raises(ScemosError, match="give a goal"):
        run(headless, room)
    blind = dataclasses.replace(models, planner=models.planner.clone(goal_input=False))
    with pytest.raises(ScemosError, match="no goal input"):
        run(blind, room, goal_targets=TARGETS[0])
    with pytest.raises(ScemosError, match="goal_targets"):
        run(models, room, goal_targets=[[1.0, np.nan]])


def test_outputs_carry_the_world_goals(models, room, tmp_path):
    from scemos_jax.generate.outputs import write_outputs

    m = run(models, room, goal_targets=TARGETS[1])
    written = write_outputs(m, str(tmp_path), "g", out_fps=20.0, video=False)
    saved = np.load(written["npz"])
    np.testing.assert_allclose(saved["goals"], m.goals)
    np.testing.assert_array_equal(saved["goal_frames"], [0, 2 * 4 * models.bev_every])  # 10 -> 20 fps


GOAL_MEAN = np.array([0.5, 2.0, 3.0], np.float32)


def _evaluate(workdir, models, tmp_path, monkeypatch, *overrides):
    """`evaluate_workdir` of the tiny config on a long dataset with `models` (a goal-input planner),
    the calls to `generate` spied on: (calls [(kwargs, motions)], report, cases, root)."""
    import scemos_jax.generate as gen
    from pipeline_fixtures import write_long_dataset
    from scemos_jax.configs import load_config
    from scemos_jax.evaluate import reconstruction, runner
    from scemos_jax.train import task_planner

    root = write_long_dataset(tmp_path / "data")
    evaluator = load_config("experiments/evaluator.py:tiny", [f"--config.encoders.text_dim={gw.TEXT_DIM}"])
    if not (workdir / "evaluator").exists():  # the workdir is the module's
        gw.write_train_workdir(evaluator, workdir / "evaluator", seed=5)
    (workdir / "manifest.json").unlink(missing_ok=True)  # built for this call's dataset
    config = load_config("experiments/scemos.py:tiny", [
        f"--config.data.root={root}", "--config.evaluate.teacher_forced=false", "--config.evaluate.shuffled_bev=false",
        "--config.evaluate.without_refiner=false", "--config.evaluate.voxel=0.1", "--config.generate.greedy=true",
        *overrides])
    calls = []

    def spy_generate(*args, **kwargs):
        out = generate(*args, **kwargs)
        calls.append((kwargs, out))
        return out

    monkeypatch.setattr(gen, "generate", spy_generate)
    monkeypatch.setattr(gen, "load_models", lambda w, which="latest": models)
    monkeypatch.setattr(task_planner, "train_goal_mean", lambda cfg: GOAL_MEAN)
    monkeypatch.setattr(reconstruction, "reconstruction_row", lambda *a, **k: {"mpjpe_mm": None})
    report = runner.evaluate_workdir(workdir, config, out=str(tmp_path / "report.json"), progress=False,
                                     log=lambda s: None)
    cases = runner.manifest_for(workdir / "manifest.json", root, 10.0, config.evaluate.max_cases,
                                config.evaluate.max_frames, config.evaluate.min_frames, config.evaluate.seed)["cases"]
    return calls, report, cases, root


def test_evaluation_builds_the_oracle_goal_row(workdir, models, tmp_path, monkeypatch):
    from scemos_jax.dataset import open_dataset
    from scemos_jax.evaluate import runner

    calls, report, cases, root = _evaluate(workdir, models, tmp_path, monkeypatch)
    calls = [(kw.get("goal_targets"), out) for kw, out in calls]
    mean = GOAL_MEAN
    ds = open_dataset(root)
    ends = []
    for c in cases:  # the ground-truth root at the annotation's last capture frame
        joints = np.asarray(ds.sequence(c["sequence"]).joints)
        ends.append(joints[c["capture"][1] - 1, 0, [0, 2]])
    assert [t is None for t, _ in calls] == [True, False]  # SceMoS (the head's goal), then the oracle row
    np.testing.assert_allclose(calls[1][0], ends, atol=1e-6)
    assert all(np.allclose(m.goals, e) for m, e in zip(calls[1][1], ends))
    assert runner.ORACLE in report["table1"]
    for stratum in report["strata"].values():
        assert stratum["rows"][runner.ORACLE]["seeds"] == 1
    assert f"{runner.ORACLE} − {runner.SCEMOS}" in report["paired"]
    assert not any("oracle" in n for n in report["notes"])
    # the head's first-capture error against chance, in metres, in the case's stratum
    c, head = cases[0], calls[0][1][0].goals[0]
    cell = report["goal_head"][c["stratum"]]
    assert cell["head_m"]["value"] == pytest.approx(float(np.linalg.norm(head - ends[0])))
    chance = goals.world_from_body(np.array([[*c["start"], c["yaw"]]]), mean[None, :2])[0]
    assert cell["chance_m"]["value"] == pytest.approx(float(np.linalg.norm(chance - ends[0])))
    md = (tmp_path / "report.md").read_text()
    assert f"| {runner.ORACLE} |" in md and "## Goal head at the first capture" in md


def test_evaluation_with_candidates_adds_the_one_candidate_row(workdir, models, tmp_path, monkeypatch):
    from scemos_jax.evaluate import runner

    calls, report, cases, _ = _evaluate(workdir, models, tmp_path, monkeypatch, "--config.generate.candidates=2",
                                        "--config.evaluate.oracle_goal=false")
    assert [kw["candidates"] for kw, _ in calls] == [2, 1]  # SceMoS, then the same cases sampled once
    kept = calls[0][1]
    assert all(m.candidate_scores is not None and len(m.candidate_scores) == 2 for m in kept)
    assert all(m.candidate_scores is None for m in calls[1][1])
    assert {runner.SCEMOS, runner.ONE_CANDIDATE} <= set(report["table1"])
    assert f"{runner.SCEMOS} − {runner.ONE_CANDIDATE}" in report["paired"]
    assert f"| {runner.ONE_CANDIDATE} |" in (tmp_path / "report.md").read_text()
