"""`scemos tokenize`: codes and reconstructions of every sequence, keyed by the checkpoint; and the
refiner and planner streams that read them."""

from __future__ import annotations

import os

import jax
import numpy as np
import pytest

from pipeline_fixtures import save_untrained_tokenizer, tiny_config, write_long_dataset
from scemos_jax import cli
from scemos_jax.features import cache
from scemos_jax.train import input_pipeline
from scemos_jax.features.prepare import prepare
from scemos_jax.features.token_store import TokenStore
from scemos_jax.train.tokens import chunk_plan, tokens_dir
from scemos_jax.errors import ScemosError
from scemos_jax.models.registry import build_model


@pytest.fixture(scope="session")
def tokenized(tmp_path_factory):
    base = tmp_path_factory.mktemp("tokenize")
    root = write_long_dataset(base / "long")
    config = tiny_config("tokenizer", root)
    prepare(config, workers=1, progress=False, log=lambda _: None)
    workdir, state = save_untrained_tokenizer(config, base / "vq")
    assert cli.main(["tokenize", "--workdir", workdir, "--no-progress"]) == 0
    return root, config, workdir, state


def test_chunk_plan_keeps_each_token_once():
    assert chunk_plan(50, 80, 4) == (13, [(0, 0, 13)])
    n_tok, plan = chunk_plan(190, 80, 4)
    assert n_tok == 48 and plan == [(0, 0, 20), (80, 20, 40), (112, 40, 48)]


def test_tokens_cover_every_sequence(tokenized, capsys):
    root, config, workdir, state = tokenized
    store = TokenStore(tokens_dir(workdir))
    motion = cache.MotionCache(cache.part_dir(config, "motion"))
    assert {s["split"] for s in store.meta["sequences"]} == {"train", "val", "test"}
    for s in motion.sequences:
        n_tok = store.by_id[s["id"]]["num_tokens"]
        assert n_tok == -(-s["length"] // 4)
    assert store.codes.shape == (sum(s["num_tokens"] for s in store.meta["sequences"]),)
    assert store.recon.shape == (4 * store.codes.shape[0], 263) and np.isfinite(store.recon).all()
    assert 0 <= store.codes.min() and store.codes.max() < 32
    # the first window of a sequence, encoded directly, gives the stored codes
    model = build_model("tokenizer", config)
    variables = {"params": state.params, **state.extra}
    rows = motion.rows(motion.by_id["a_long"])
    x = (np.asarray(motion.features[rows.start:rows.start + 80]) - motion.stats.mean) / motion.stats.std
    codes, _ = model.apply(variables, x[None].astype(np.float32), method=model.encode)
    np.testing.assert_array_equal(np.asarray(codes[0]), store.sequence_codes("a_long")[:20])
    assert cli.main(["tokenize", "--workdir", workdir, "--no-progress"]) == 0
    assert "up to date" in capsys.readouterr().out


def test_refiner_stream_reads_reconstructions(tokenized):
    root, _, workdir, _ = tokenized
    config = tiny_config("refiner", root, f"--config.tokenizer_workdir={workdir}")
    records, loader = input_pipeline.make_source(config, "refiner", "train")
    store = TokenStore(tokens_dir(workdir))
    motion = cache.MotionCache(cache.part_dir(config, "motion"))
    seq, start = (int(v) for v in records[2])
    example = loader(2)
    sid = motion.sequences[seq]["id"]
    offset = store.frame_rows(sid) + start
    np.testing.assert_array_equal(example["motion"], store.recon[offset:offset + 80])
    rows = motion.rows(seq)
    true = (np.asarray(motion.features[rows.start + start:rows.start + start + 80]) - motion.stats.mean) / motion.stats.std
    np.testing.assert_allclose(example["trajectory"], true[:, :3], rtol=1e-6)
    batch = next(input_pipeline.make_train_iterator(config, "refiner", 4, 0, 1))
    assert batch["motion"].shape == (4, 80, 263) and batch["trajectory"].shape == (4, 80, 3)


def test_planner_stream_uses_tokens_text_and_bev(tokenized):
    root, _, workdir, _ = tokenized
    config = tiny_config("planner", root, f"--config.tokenizer_workdir={workdir}")
    config.data.bev_capture_stride = 150  # few renders: the test checks wiring, not images
    with pytest.raises(ScemosError, match="scemos prepare --config planner:tiny"):
        input_pipeline.make_train_iterator(config, "planner", 4, 0, 1)
    prepare(config, workers=1, progress=False, log=lambda _: None)
    records, loader = input_pipeline.make_source(config, "planner", "train")
    store = TokenStore(tokens_dir(workdir))
    motion = cache.MotionCache(cache.part_dir(config, "motion"))
    # a_long's second annotation: capture [150, 330) -> tokens [12, 28) (109 feature frames), 12 of context
    ids = [motion.sequences[int(r[0])]["id"] for r in records]
    i = next(k for k, r in enumerate(records) if ids[k] == "a_long" and r[1] == 12)
    row = loader(i)
    codes = store.sequence_codes("a_long")
    assert row["tokens"][:12].tolist() == codes[:12].tolist()
    assert row["targets"][row["loss_mask"] > 0].tolist() == codes[12:28].tolist() + [32]
    text = cache.TextCache(cache.part_dir(config, "text"))
    np.testing.assert_array_equal(row["text"], text.features[text.lookup("keep walking past the step")])
    bev = cache.BevCache(cache.part_dir(config, "bev"))
    # first span frame: model 48 -> capture 144 -> the render at capture frame 0 (stride 150)
    np.testing.assert_array_equal(row["bev_image"], bev.images[bev.row("a_long", 0)])
    assert row["bev_image"].shape == (32, 32, 3) and row["bev_image"].dtype == np.uint8
    batch = next(input_pipeline.make_train_iterator(config, "planner", 4, 0, 1))
    assert batch["tokens"].shape == (4, 40) and batch["text_mask"].dtype == bool


def test_missing_tokens_name_the_tokenize_command(tokenized, tmp_path):
    root, config, _, _ = tokenized
    workdir, _ = save_untrained_tokenizer(config, tmp_path / "other")
    refiner = tiny_config("refiner", root, f"--config.tokenizer_workdir={workdir}")
    with pytest.raises(ScemosError, match=f"run: scemos tokenize --workdir {workdir}"):
        input_pipeline.make_source(refiner, "refiner", "train")


def test_planner_training_draws_goals_and_resume(tokenized):
    """Inner chunk starts keep the true preceding tokens, some rows start from BOS, every row's goal is
    where its annotation ends (a_long walks straight), and the drawn stream is seeded and resumable."""
    from scemos_jax.features.planner_samples import Span, draw_chunk, special_ids

    root, _, workdir, _ = tokenized
    config = tiny_config("planner", root, f"--config.tokenizer_workdir={workdir}",
                         "--config.rows.p_inner_start=1.0", "--config.rows.p_bos=0.3")
    config.data.bev_capture_stride = 150
    prepare(config, workers=1, progress=False, log=lambda _: None)
    records, loader = input_pipeline.make_source(config, "planner", "train")
    motion = cache.MotionCache(cache.part_dir(config, "motion"))
    codes = TokenStore(tokens_dir(workdir)).sequence_codes("a_long")
    bos = special_ids(32)["bos"]
    i = next(k for k, r in enumerate(records) if motion.sequences[int(r[0])]["id"] == "a_long" and r[1] == 12)
    seen_bos = seen_context = 0
    starts = set()
    for draw in range(40):
        row = loader.draw(i, np.random.default_rng(draw))
        # the same draws by hand: a start inside the annotation's tokens [12, 28), then BOS or not
        rng = np.random.default_rng(draw)
        chunk = draw_chunk(Span(12, 28, True), 12, 28, 20, 1.0, rng)
        starts.add(chunk.start)
        first = int(np.flatnonzero(row["loss_mask"])[0])  # the input before the first target
        assert row["targets"][first:first + chunk.end - chunk.start].tolist() == codes[chunk.start:28].tolist()
        if rng.random() < 0.3:
            assert row["tokens"][0] == bos and first == 0
            seen_bos += 1
        else:
            assert row["tokens"][:first + 1].tolist() == codes[max(0, chunk.start - 19):chunk.start].tolist()
            seen_context += 1
        goal = loader._goal(int(records[i][0]), chunk.start, 28)
        np.testing.assert_array_equal(row["goal"], goal)
    assert seen_bos > 3 and seen_context > 3 and len(starts) > 5 and min(starts) > 12
    # a_long: a straight 5.04 m walk over capture frames 0..329 at constant speed; its second annotation
    # runs to the last feature frame (108 = capture 324), so the recorded chunk's goal (from model frame
    # 48 = capture 144) is the rest of the walk, straight ahead, 6 s later
    goal = loader.goal(i)
    np.testing.assert_allclose(goal[:2], [0.0, np.hypot(3.9, 3.2) * (324 - 144) / 329], atol=0.01)
    np.testing.assert_allclose(goal[2], (108 - 48) / 10.0, atol=1e-5)
    a, b = (input_pipeline.make_train_iterator(config, "planner", 4, 0, 1) for _ in range(2))
    first = [next(a) for _ in range(2)]
    for x, y in zip(first, [next(b) for _ in range(2)]):
        np.testing.assert_array_equal(x["tokens"], y["tokens"])
        np.testing.assert_array_equal(x["goal"], y["goal"])
    state = a.get_state()
    expected = [next(a) for _ in range(3)]
    resumed = input_pipeline.make_train_iterator(config, "planner", 4, 0, 1)
    resumed.set_state(state)
    for x, y in zip(expected, [next(resumed) for _ in range(3)]):
        np.testing.assert_array_equal(x["tokens"], y["tokens"])
        np.testing.assert_array_equal(x["goal"], y["goal"])


def test_goal_validation_reports_error_and_chance(tokenized):
    from models_fixtures import numpy_variables
    from scemos_jax.train import task_planner

    root, _, workdir, _ = tokenized
    config = tiny_config("planner", root, f"--config.tokenizer_workdir={workdir}",
                         "--config.model.loss.goal_weight=0.1")
    config.data.bev_capture_stride = 150
    prepare(config, workers=1, progress=False, log=lambda _: None)
    model = build_model("planner", config)
    assert model.predict_goal
    row = next(input_pipeline.make_eval_iterator(config, "planner", 2))
    variables = numpy_variables(model, row["tokens"], row["text"], row["text_mask"], row["bev_image"])
    out = task_planner.goal_validation(config, variables, batch_size=4)
    records, loader = input_pipeline.make_source(config, "planner", "val")
    goals = np.stack([loader.goal(i) for i in range(len(records))])
    mean = task_planner.train_goal_mean(config)
    assert out["chunks"] == len(records) > 0
    np.testing.assert_allclose(out["goal_chance_m"], np.linalg.norm(goals[:, :2] - mean[:2], axis=1).mean(), rtol=1e-5)
    np.testing.assert_allclose(out["goal_chance_s"], np.abs(goals[:, 2] - mean[2]).mean(), rtol=1e-5)
    assert np.isfinite(out["goal_err_m"]) and out["goal_err_m"] > 0


def test_tokenize_the_best_checkpoint(tokenized, tmp_path, capsys):
    """`--checkpoint best` encodes with checkpoints_best/ (here other variables, at another step) and
    names the folder after that checkpoint; the newest one's tokens stay as they are."""
    import shutil

    import jax

    from scemos_jax import configs
    from scemos_jax.train.checkpoint import BEST_FOLDER, Checkpointer, checkpoint_identity

    root, config, workdir, state = tokenized
    w = str(tmp_path / "vq")
    shutil.copytree(workdir, w, ignore=shutil.ignore_patterns("tokens"))
    assert cli.main(["tokenize", "--workdir", w, "--checkpoint", "best", "--no-progress"]) == 2
    assert "checkpoints_best: no best checkpoint" in capsys.readouterr().err  # none kept yet
    step_dtype = np.asarray(state.step).dtype  # the digest covers dtypes: keep the state's
    best = state.replace(step=np.asarray(3, step_dtype), params=jax.tree.map(lambda p: -p, state.params))
    ckpt = Checkpointer(w, 1, folder=BEST_FOLDER)
    ckpt.save(best, input_pipeline.make_train_iterator(config, "tokenizer", 2, 0, 1), configs.config_to_json(config))
    ckpt.close()
    assert cli.main(["tokenize", "--workdir", w, "--checkpoint", "best", "--no-progress"]) == 0
    step, digest = checkpoint_identity(w, "best")
    out = tokens_dir(w, which="best")
    assert step == 3 and out.endswith(f"step3-{digest[:12]}") and capsys.readouterr().out.strip().endswith(out)
    assert not os.path.isdir(tokens_dir(w))  # the newest checkpoint's tokens were not made
    model = build_model("tokenizer", config)
    motion = cache.MotionCache(cache.part_dir(config, "motion"))
    rows = motion.rows(motion.by_id["a_long"])
    x = (np.asarray(motion.features[rows.start:rows.start + 80]) - motion.stats.mean) / motion.stats.std
    codes, _ = model.apply({"params": best.params, **best.extra}, x[None].astype(np.float32), method=model.encode)
    stored = TokenStore(out).sequence_codes("a_long")[:20]
    np.testing.assert_array_equal(np.asarray(codes[0]), stored)
    assert not np.array_equal(stored, TokenStore(tokens_dir(workdir)).sequence_codes("a_long")[:20])
