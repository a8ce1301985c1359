"""The recursive generation loop with tiny random-weight models (workdir written by the real
checkpoint code): shapes, window-decoding equality, online height maps, determinism, guidance."""

from __future__ import annotations

import sys
import pathlib

import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import generate_workdir as gw  # noqa: E402

from scemos_jax.errors import DataError, ScemosError  # noqa: E402
from scemos_jax.generate import Ablations, generate, load_models  # noqa: E402
from scemos_jax.generate.loop import integrate  # noqa: E402
from scemos_jax.generate.sampling import guided_logits, top_k_filter  # noqa: E402
from scemos_jax.generate.sensing import BatchHeightMaps  # noqa: E402
from scemos_jax.models.tokenizer import MotionVQVAE  # noqa: E402
from scemos_jax.motion import MotionOrigin, trajectory_from_features  # noqa: E402
from scemos_jax.motion.layout import FEATURE_DIM  # noqa: E402
from scemos_jax.scene.heightmap import HeightMapSampler  # noqa: E402

FRAMES = 40            # 10 tokens: inside one decoder window (two BEV chunks of the tiny planner's 5)
TEXTS = ["walk to the sofa", "sit down on it"]
STARTS = np.array([[4.0, 4.0], [3.0, 5.0]])
YAWS = np.array([0.3, -1.0])


def floor(size=8.0, boxes=()):
    """A floor [0, size]² at y = 0 plus boxes (centre x, z, half-size, height), coloured grey."""
    parts = [trimesh.creation.box((size, 0.02, size), trimesh.transformations.translation_matrix((size / 2, -0.01, size / 2)))]
    for cx, cz, half, h in boxes:
        parts.append(trimesh.creation.box((2 * half, h, 2 * half), trimesh.transformations.translation_matrix((cx, h / 2, cz))))
    mesh = trimesh.util.concatenate(parts)
    mesh.visual.face_colors = np.array([180, 180, 180, 255], np.uint8)
    return mesh


@pytest.fixture(scope="session")
def workdir(tmp_path_factory):
    return gw.write_tiny_workdir(tmp_path_factory.mktemp("gen") / "W")


@pytest.fixture(scope="session")
def models(workdir):
    return load_models(workdir, text_encoder=gw.HashedTextEncoder())


@pytest.fixture(scope="session")
def room():
    return floor(boxes=[(1.0, 1.0, 0.4, 0.5)])


def run(models, scenes, **kw):
    args = dict(frames=FRAMES, seed=0, cfg_scale=2.0, temperature=1.0, top_k=0, stop_at_end=False)
    args.update(kw)
    n = len(scenes)
    return generate(models, scenes, [TEXTS] * n, STARTS[:n], YAWS[:n], **args)


@pytest.fixture(scope="session")
def motions(models, room):
    return run(models, [room])


def test_loop_returns_finite_joints_of_the_right_length(motions, models):
    assert len(motions) == 1
    for m in motions:
        assert m.joints.shape == (FRAMES, 22, 3) and np.isfinite(m.joints).all()
        assert m.fps == models.fps and m.texts == TEXTS and len(m.tokens) == FRAMES // 4
        assert m.heightmaps.shape == (FRAMES // 4, models.grid, models.grid)
        assert m.spans == [(0, FRAMES // 2), (FRAMES // 2, FRAMES)]  # two chained instructions share the budget
        assert (m.tokens >= 0).all() and (m.tokens < models.codebook_size).all()
    np.testing.assert_allclose(motions[0].joints[0, 0, [0, 2]], STARTS[0], atol=1e-5)
    for key in ("token_loop_s", "heightmap_s", "bev_render_s", "bev_encode_s", "refiner_s", "projection_s", "total_s"):
        assert motions[0].timing[key] >= 0


def test_token_by_token_decoding_equals_window_decoding(models, room):
    [m] = run(models, [room], refine=False)
    out = models.tokenizer.apply(models.tokenizer_vars, jnp.asarray(m.tokens[None]), jnp.asarray(m.heightmaps[None]),
                             method=MotionVQVAE.decode)
    si = np.asarray(out[0], np.float64) * models.stats.std + models.stats.mean
    np.testing.assert_allclose(m.features, si, rtol=1e-4, atol=1e-4)


def test_sliding_window_beyond_one_window(models, room):
    n = models.window_tokens + 3
    [m] = run(models, [room], frames=4 * n, refine=False, bev_every=models.window_tokens)
    assert len(m.tokens) == n
    out = models.tokenizer.apply(models.tokenizer_vars, jnp.asarray(m.tokens[None, -models.window_tokens:]),
                             jnp.asarray(m.heightmaps[None, -models.window_tokens:]), method=MotionVQVAE.decode)
    si = np.asarray(out[0, -4:], np.float64) * models.stats.std + models.stats.mean
    np.testing.assert_allclose(m.features[-4:], si, rtol=1e-4, atol=1e-4)


def test_maps_are_read_at_the_generated_roots(models, room):
    [m] = run(models, [room], refine=False)
    origin = MotionOrigin(x=np.float64(STARTS[0, 0]), z=np.float64(STARTS[0, 1]), yaw=np.float64(YAWS[0]))
    yaw, root = trajectory_from_features(m.features.astype(np.float64), origin, models.fps)
    ends = np.arange(len(m.tokens)) * 4 - 1  # token t's map: the last frame of token t-1 (token 0: frame 0)
    ends[0] = 0
    np.testing.assert_allclose(m.map_poses[:, 0], root[ends, 0], atol=1e-4)
    np.testing.assert_allclose(m.map_poses[:, 1], root[ends, 2], atol=1e-4)
    np.testing.assert_allclose(np.cos(m.map_poses[:, 2] - yaw[ends]), 1.0, atol=1e-6)
    sampler = HeightMapSampler(room, models.grid, models.radius, models.ceiling_cut)
    np.testing.assert_allclose(m.heightmaps, sampler.sample(m.map_poses[:, :2], m.map_poses[:, 2]), atol=1e-6)


def test_token_by_token_root_integration_is_the_motion_trajectory():
    # The loop integrates the root one token at a time from the pose it carries; that must be the
    # trajectory of the whole motion at each token's last frame (a pending-velocity slip would not).
    rng = np.random.default_rng(4)
    n, fps = 5, 20.0
    feats = rng.normal(0.0, 1.0, (2, 4 * n, FEATURE_DIM))
    origin = MotionOrigin(x=STARTS[:, 0], z=STARTS[:, 1], yaw=YAWS)
    yaw, root = trajectory_from_features(feats, origin, fps)
    pose, pending = np.concatenate([STARTS, YAWS[:, None]], axis=1), np.zeros((2, 3))
    for t in range(n):
        pose, pending = integrate(pose, pending, feats[:, 4 * t:4 * t + 4], fps)
        last = 4 * t + 3
        np.testing.assert_allclose(pose, np.stack([root[:, last, 0], root[:, last, 2], yaw[:, last]], 1),
                                   rtol=0, atol=1e-12)


def test_a_box_put_under_the_path_reaches_the_decoder(models):
    flat = floor()
    [a] = run(models, [flat], refine=False)
    x, z = a.map_poses[5, :2]
    boxed = floor(boxes=[(x, z, 0.1, 0.4)])
    [b] = run(models, [boxed], refine=False)
    sees = np.flatnonzero(b.heightmaps.max(axis=(1, 2)) > 0.39)
    assert len(sees) and sees[0] <= 5  # the map at the generated root of token <= 5 shows the box
    first = sees[0]
    np.testing.assert_array_equal(b.tokens[:first], a.tokens[:first])  # identical until the box is seen
    assert np.allclose(a.heightmaps.max(), 0.0, atol=1e-6)


def test_deterministic_per_seed(models, room, motions):
    again = run(models, [room])
    for m, n in zip(motions, again):
        np.testing.assert_array_equal(m.tokens, n.tokens)
        np.testing.assert_array_equal(m.joints, n.joints)
    others = [run(models, [room], seed=s)[0] for s in (1, 2)]
    assert any(not np.array_equal(motions[0].tokens, o.tokens) for o in others)


def test_a_batch_of_two_scenes_matches_each_alone(models, room):
    other = floor(size=6.0, boxes=[(4.5, 4.5, 0.3, 0.8)])
    batch = run(models, [room, other], temperature=1e-4)
    for i, scene in enumerate([room, other]):
        [alone] = generate(models, [scene], [TEXTS], STARTS[i:i + 1], YAWS[i:i + 1], frames=FRAMES, seed=0,
                           cfg_scale=2.0, temperature=1e-4, stop_at_end=False)
        np.testing.assert_array_equal(batch[i].tokens, alone.tokens)
        np.testing.assert_allclose(batch[i].joints, alone.joints, atol=1e-4)
        assert batch[i].scene_id == "mesh"


_FORWARD = {}


def _full_forward_logits(models, motion, room, text_k=0, drop=False):
    """Planner logits without a cache, for the first chunk: inputs [BOS, z_0, ..., z_{n-2}]."""
    from scemos_jax.scene.bev import make_bev_renderer

    image = make_bev_renderer(room, models.bev_view, size=models.bev_size, ceiling_cut=models.ceiling_cut,
                              extent=models.bev_extent).render(motion.start, motion.yaw, seed=0)
    text, mask = models.text_encoder.encode([motion.texts[text_k]], max_length=models.text_len)
    n = FRAMES // 8  # the first instruction's tokens
    seq = np.concatenate([[models.codebook_size + 2], motion.tokens[: n - 1]])[None].astype(np.int32)
    d = jnp.asarray([drop])
    if "f" not in _FORWARD:
        import jax
        _FORWARD["f"] = jax.jit(models.planner.apply)
    return np.asarray(_FORWARD["f"]({"params": models.planner_params}, jnp.asarray(seq), jnp.asarray(text),
                                    jnp.asarray(mask), jnp.asarray(image[None]), d, d))[0]


def test_guided_tokens_match_a_cache_free_forward_pass(models, room):
    [m] = run(models, [room], temperature=1e-4)
    cond = _full_forward_logits(models, m, room)
    uncond = _full_forward_logits(models, m, room, drop=True)
    guided = np.asarray(guided_logits(cond, uncond, 2.0))
    np.testing.assert_array_equal(m.tokens[: FRAMES // 8], guided[:, : models.codebook_size].argmax(-1))


def test_cfg_scale_one_is_the_conditional_branch(models, room):
    [m] = run(models, [room], cfg_scale=1.0, greedy=True)
    cond = _full_forward_logits(models, m, room)
    np.testing.assert_array_equal(m.tokens[: FRAMES // 8], cond[:, : models.codebook_size].argmax(-1))
    c, u = jnp.asarray(cond), jnp.asarray(cond[::-1])
    np.testing.assert_allclose(guided_logits(c, u, 1.0), c, atol=1e-6)


def test_top_k_keeps_k_entries():
    logits = jnp.asarray([[0.1, 3.0, 2.0, -1.0, 0.5]])
    kept = np.asarray(top_k_filter(logits, 2))
    assert (kept > -1e29).sum() == 2 and kept[0, 1] == 3.0 and kept[0, 2] == 2.0


def test_the_bev_is_recaptured_at_the_current_root_every_bev_stride_tokens(models, room, monkeypatch):
    """The tiny planner's overhead view (experiments/planner.py:tiny, data.bev_stride = 5): each motion's
    BEV is rendered at tokens 0, 5, 10, at the pose where that token's height map is read (no stale BEV)."""
    from scemos_jax.generate import sensing

    assert models.bev_view == "overhead" and models.bev_every == 5
    renders, maps = [], []
    real_render, real_sample = sensing.BevRenderers.render, sensing.BatchHeightMaps.sample

    def spy_render(self, scene_index, xz, yaw, seed=0):
        assert self.view == "overhead"
        renders.append((scene_index, *np.asarray(xz, float), float(yaw)))
        return real_render(self, scene_index, xz, yaw, seed)

    def spy_sample(self, xz, yaw):
        maps.append(np.concatenate([np.asarray(xz, float), np.asarray(yaw, float)[:, None]], axis=1))
        return real_sample(self, xz, yaw)

    monkeypatch.setattr(sensing.BevRenderers, "render", spy_render)
    monkeypatch.setattr(sensing.BatchHeightMaps, "sample", spy_sample)
    n_tokens = 12
    # One instruction (chunks restart with each one); the batch test's sampling, so its compiled loop.
    generate(models, [room, floor(size=6.0)], ["walk to the sofa"] * 2, STARTS, YAWS, frames=4 * n_tokens, seed=0,
             cfg_scale=2.0, temperature=1.0, top_k=0, stop_at_end=False, refine=False)
    chunk_starts = list(range(0, n_tokens, models.bev_every))
    assert len(renders) == 2 * len(chunk_starts) and len(maps) == n_tokens
    for k, t in enumerate(chunk_starts):
        for b in range(2):
            scene_index, x, z, yaw = renders[2 * k + b]
            assert scene_index == b
            np.testing.assert_allclose([x, z, yaw], maps[t][b], atol=1e-9)
    np.testing.assert_allclose(np.array(renders[:2])[:, 1:], np.c_[STARTS, YAWS], atol=1e-9)
    assert np.abs(maps[10] - maps[0]).max() > 1e-3  # the motions moved: a stale BEV would be caught


def test_batch_heightmaps_in_one_call_match_each_scene(models):
    a, b = floor(boxes=[(2.0, 2.0, 0.5, 0.3)]), floor(size=5.0, boxes=[(1.0, 3.0, 0.4, 0.7)])
    sampler = BatchHeightMaps([a, b], [0, 1, 1, 0], 16, 0.6, 2.0)
    xz = np.array([[2.1, 2.2], [1.2, 2.9], [4.9, 0.1], [7.9, 7.9]])
    yaw = np.array([0.0, 1.0, 2.0, -0.5])
    got = sampler.sample(xz, yaw)
    for i, mesh in enumerate([a, b, b, a]):
        want = HeightMapSampler(mesh, 16, 0.6, 2.0).sample(xz[i:i + 1], yaw[i:i + 1])[0]
        np.testing.assert_allclose(got[i], want, atol=1e-6)


def test_load_models_names_what_is_missing(tmp_path, workdir):
    import shutil

    w = tmp_path / "W"
    shutil.copytree(workdir, w)
    shutil.rmtree(w / "planner")
    with pytest.raises(DataError, match="planner"):
        load_models(w, text_encoder=gw.HashedTextEncoder())
    with pytest.raises(DataError, match="not found"):
        load_models(tmp_path / "nowhere")


def test_ground_truth_ablation_needs_poses(models, room):
    with pytest.raises(ScemosError, match="ground_truth_poses"):
        generate(models, [room], TEXTS, STARTS[:1], YAWS[:1], ablations=Ablations(scene_source="ground_truth"))


def test_bev_scenes_plan_from_another_scene_but_maps_come_from_the_own_one(models, room):
    # A smaller, fuller room (another BEV view) with a platform under the start.
    other = floor(size=5.0, boxes=[(STARTS[0, 0], STARTS[0, 1], 0.8, 0.3), (1.5, 1.5, 1.0, 1.5), (1.0, 4.0, 0.5, 1.2)])
    [own] = run(models, [room], temperature=1e-4)
    [shuffled] = run(models, [room], temperature=1e-4, ablations=Ablations(bev_scenes=[other]))
    # The planner saw the other scene's BEV, aimed at this motion's own start.
    cond = _full_forward_logits(models, shuffled, other)
    uncond = _full_forward_logits(models, shuffled, other, drop=True)
    guided = np.asarray(guided_logits(cond, uncond, 2.0))
    np.testing.assert_array_equal(shuffled.tokens[: FRAMES // 8], guided[:, : models.codebook_size].argmax(-1))
    sampled = run(models, [room], ablations=Ablations(bev_scenes=[other]))[0]  # temperature 1: the BEV moves the draws
    assert not np.array_equal(sampled.tokens, run(models, [room])[0].tokens)
    # The decoder's maps are still the motion's own scene at its generated roots, not the other's.
    poses = shuffled.map_poses
    mine = HeightMapSampler(room, models.grid, models.radius, models.ceiling_cut).sample(poses[:, :2], poses[:, 2])
    theirs = HeightMapSampler(other, models.grid, models.radius, models.ceiling_cut).sample(poses[:, :2], poses[:, 2])
    np.testing.assert_allclose(shuffled.heightmaps, mine, atol=1e-6)
    assert theirs[0].max() > 0.29 and shuffled.heightmaps[0].max() < 1e-6
    [same] = run(models, [room], temperature=1e-4, ablations=Ablations(bev_scenes=[room]))
    np.testing.assert_array_equal(same.tokens, own.tokens)
    with pytest.raises(ScemosError, match="bev_scenes"):
        run(models, [room], ablations=Ablations(bev_scenes=[room, other]))


def test_whole_window_decoding_gives_the_streamed_motion(models, room, motions):
    [m] = run(models, [room], ablations=Ablations(no_stream=True))  # the benchmark's comparison: a whole window decoded per token
    np.testing.assert_array_equal(m.tokens, motions[0].tokens)
    np.testing.assert_allclose(m.features, motions[0].features, rtol=1e-4, atol=1e-4)


def test_evaluation_runs_the_shuffled_row_through_bev_scenes(models, room, monkeypatch):
    from ml_collections import ConfigDict

    from scemos_jax.evaluate import runner
    from scemos_jax.generate import sensing

    # Which mesh each BEV is rendered from, recorded at the renderer: this decides the row, whatever
    # tokens a random model samples from those pixels (which differ between Mitsuba variants).
    rendered_from = []
    render = sensing.BevRenderers.render

    def spy(self, scene_index, *args, **kwargs):
        rendered_from.append(self.scenes[scene_index])
        return render(self, scene_index, *args, **kwargs)

    monkeypatch.setattr(sensing.BevRenderers, "render", spy)

    other = floor(size=5.0, boxes=[(STARTS[0, 0], STARTS[0, 1], 0.8, 0.3), (1.5, 1.5, 1.0, 1.5), (1.0, 4.0, 0.5, 1.2)])
    scenes = {"a": room, "b": other}
    ds = type("Scenes", (), {"scene": lambda self, sid: scenes[sid]})()
    case = {"scene": "a", "start": STARTS[0].tolist(), "yaw": float(YAWS[0]), "frames": FRAMES, "seed": 0,
            "instructions": TEXTS}
    gen_cfg = ConfigDict({"batch": 1, "cfg_scale": 2.0, "temperature": 1.0, "top_k": 0, "greedy": False, "bev_every": 0})
    [shuffled] = runner.generate_cases(models, ds, [case], gen_cfg, progress=False, bev_scenes=["b"])
    assert rendered_from and all(s is other for s in rendered_from)
    rendered_from.clear()
    [direct] = generate(models, [room], [TEXTS], STARTS[:1], YAWS[:1], frames=FRAMES, seed=0, cfg_scale=2.0,
                        ablations=Ablations(bev_scenes=[other]))
    np.testing.assert_allclose(shuffled, direct.joints[:FRAMES], atol=1e-6)
    rendered_from.clear()
    runner.generate_cases(models, ds, [case], gen_cfg, progress=False)
    assert rendered_from and all(s is room for s in rendered_from)


def test_evaluation_keeps_the_unrefined_samples_for_the_without_refiner_row(models, room):
    from ml_collections import ConfigDict

    from scemos_jax.evaluate import runner

    ds = type("Scenes", (), {"scene": lambda self, sid: room})()
    case = {"scene": "a", "start": STARTS[0].tolist(), "yaw": float(YAWS[0]), "frames": FRAMES, "seed": 0,
            "instructions": TEXTS}
    gen_cfg = ConfigDict({"batch": 1, "cfg_scale": 2.0, "temperature": 1.0, "top_k": 0, "greedy": False, "bev_every": 0})
    unrefined = []
    [refined] = runner.generate_cases(models, ds, [case], gen_cfg, progress=False, other_root=unrefined)
    [raw] = generate(models, [room], [TEXTS], STARTS[:1], YAWS[:1], frames=FRAMES, seed=0, cfg_scale=2.0,
                     refine=False)
    np.testing.assert_allclose(unrefined[0], raw.joints[:FRAMES], atol=1e-6)
    assert not np.allclose(refined, unrefined[0], atol=1e-3)  # the refiner did move the root


def test_the_scene_projection_only_adds_its_offsets_to_the_same_motion(models):
    # a floor slab whose top is 0.15 m up: every body the model puts near y = 0 has its feet in it
    sunk = trimesh.creation.box((8.0, 0.4, 8.0), trimesh.transformations.translation_matrix((4.0, -0.05, 4.0)))
    [plain] = run(models, [sunk], project=False)
    [moved] = run(models, [sunk], project=True)
    np.testing.assert_array_equal(plain.tokens, moved.tokens)  # a step after sampling: the same tokens
    assert not plain.shift.any() and moved.shift.shape == (FRAMES, 22, 3)
    assert moved.shift[:, 0, 1].mean() > 0.05  # lifted out of the slab
    np.testing.assert_allclose(moved.joints - moved.shift, plain.joints, atol=1e-5)
    np.testing.assert_allclose(moved.unrefined_joints - moved.unrefined_shift, plain.unrefined_joints, atol=1e-5)
