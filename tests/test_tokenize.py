"""`scemos tokenize`: codes and reconstructions of every sequence, keyed by the checkpoint; and the
refiner and planner streams that read them."""

from __future__ import annotations

import os

import jax
import numpy as np
import pytest

from pipeline_fixtures import save_untrained_tokenizer, tiny_config, write_long_dataset
from scemos_jax import cli
from scemos_jax.data import cache, pipeline
from scemos_jax.data.prepare import prepare
from scemos_jax.data.tokenizer_run import chunk_plan
from scemos_jax.data.tokens import TokenStore, tokens_dir
from scemos_jax.errors import ScemosError
from scemos_jax.train.task_vqvae import build_model


@pytest.fixture(scope="session")
def tokenized(tmp_path_factory):
    base = tmp_path_factory.mktemp("tokenize")
    root = write_long_dataset(base / "long")
    config = tiny_config("vqvae", root)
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
    model = build_model(config)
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
    records, loader = pipeline.make_source(config, "refiner", "train")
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
    batch = next(pipeline.make_train_iterator(config, "refiner", 4, 0, 1))
    assert batch["motion"].shape == (4, 80, 263) and batch["trajectory"].shape == (4, 80, 3)


def test_planner_stream_uses_tokens_text_and_bev(tokenized):
    root, _, workdir, _ = tokenized
    config = tiny_config("planner", root, f"--config.tokenizer_workdir={workdir}")
    config.data.bev_capture_stride = 150  # few renders: the test checks wiring, not images
    with pytest.raises(ScemosError, match="scemos prepare --config planner:tiny"):
        pipeline.make_train_iterator(config, "planner", 4, 0, 1)
    prepare(config, workers=1, progress=False, log=lambda _: None)
    records, loader = pipeline.make_source(config, "planner", "train")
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
    batch = next(pipeline.make_train_iterator(config, "planner", 4, 0, 1))
    assert batch["tokens"].shape == (4, 40) and batch["text_mask"].dtype == bool


def test_missing_tokens_name_the_tokenize_command(tokenized, tmp_path):
    root, config, _, _ = tokenized
    workdir, _ = save_untrained_tokenizer(config, tmp_path / "other")
    refiner = tiny_config("refiner", root, f"--config.tokenizer_workdir={workdir}")
    with pytest.raises(ScemosError, match=f"run: scemos tokenize --workdir {workdir}"):
        pipeline.make_source(refiner, "refiner", "train")
