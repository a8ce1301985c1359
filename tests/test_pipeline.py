"""Windows, token/height-map alignment, iterator determinism, resume and per-host sharding."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline_fixtures import tiny_config, write_long_dataset
from scemos_jax.features import cache
from scemos_jax.dataset import open_dataset
from scemos_jax.train import input_pipeline
from scemos_jax.features.prepare import prepare
from scemos_jax.features.windows import (capture_frame_of, sequence_motion, token_map_frames, window_index,
                                     window_starts)
from scemos_jax.motion import resample
from scemos_jax.motion.heading import body_heading
from scemos_jax.scene.heightmap import HeightMapSampler


@pytest.fixture(scope="session")
def prepared(tmp_path_factory):
    root = write_long_dataset(tmp_path_factory.mktemp("pipeline") / "long")
    config = tiny_config("tokenizer", root)
    prepare(config, workers=1, progress=False, log=lambda _: None)
    return root, config


def test_window_starts_cover_the_tail():
    assert window_starts(99, 80, 4).tolist() == [0, 4, 8, 12, 16, 19]
    assert window_starts(80, 80, 4).tolist() == [0]
    assert window_starts(79, 80, 4).tolist() == []
    rows = window_index([99, 10, 84], 80, 4)
    assert rows.tolist() == [[0, 0], [0, 4], [0, 8], [0, 12], [0, 16], [0, 19], [2, 0], [2, 4]]


def test_token_map_frames_are_last_frame_of_previous_token():
    assert token_map_frames(10, 4, 4).tolist() == [10, 13, 17, 21]
    assert capture_frame_of([0, 1, 7], 30.0, 10.0).tolist() == [0, 3, 21]


def test_sequence_motion_root_is_the_true_root(prepared):
    root, _ = prepared
    s = open_dataset(root).sequence("a_long")
    m = sequence_motion(np.asarray(s.joints), s.fps, 10.0)
    joints = resample(np.asarray(s.joints, np.float64), s.fps, 10.0)
    assert m.features.shape == (len(joints) - 1, 263)
    np.testing.assert_allclose(m.root[:, :2], joints[:-1, 0, ::2], atol=1e-5)
    yaw_err = np.angle(np.exp(1j * (m.root[:, 2] - body_heading(joints)[:-1])))
    assert np.abs(yaw_err).max() < 1e-5


def test_window_heightmaps_match_direct_sampling(prepared):
    root, config = prepared
    records, loader = input_pipeline.make_source(config, "tokenizer", "train")
    motion = cache.MotionCache(cache.part_dir(config, "motion"))
    ds = open_dataset(root)
    sampler = HeightMapSampler(ds.scene("room_a").mesh, grid=16, radius=0.6, ceiling_cut=2.0)
    checked = 0
    for index in (0, 3, len(records) - 1):
        seq, start = (int(v) for v in records[index])
        example = loader(index)
        rows = motion.rows(seq)
        assert example["heightmap"].shape == (20, 16, 16)
        for t in (0, 1, 7, 19):
            frame = start + (4 * t - 1 if t else 0)  # last frame of token t-1; token 0: the first frame
            pose = np.asarray(motion.root[rows.start + frame])
            expect = sampler.sample(pose[None, :2], pose[None, 2])[0]
            np.testing.assert_array_equal(example["heightmap"][t], expect)
            checked += 1
        feats = (np.asarray(motion.features[rows.start + start:rows.start + start + 80]) - motion.stats.mean) / motion.stats.std
        np.testing.assert_allclose(example["motion"], feats, rtol=1e-6)
    assert checked == 12
    # the walk crosses the step and the sofa region: some maps see raised geometry
    assert any(loader(i)["heightmap"].max() > 0.1 for i in range(len(records)))


def _take(it, n):
    return [next(it) for _ in range(n)]


def test_iterator_is_deterministic_and_resumes(prepared):
    _, config = prepared
    a = input_pipeline.make_train_iterator(config, "tokenizer", 4, 0, 1)
    b = input_pipeline.make_train_iterator(config, "tokenizer", 4, 0, 1)
    first_a, first_b = _take(a, 3), _take(b, 3)
    for x, y in zip(first_a, first_b):
        np.testing.assert_array_equal(x["motion"], y["motion"])
    state = a.get_state()
    expected = _take(a, 4)  # crosses an epoch boundary (fewer than 16 train windows)
    resumed = input_pipeline.make_train_iterator(config, "tokenizer", 4, 0, 1)
    resumed.set_state(state)
    for x, y in zip(expected, _take(resumed, 4)):
        np.testing.assert_array_equal(x["motion"], y["motion"])
        np.testing.assert_array_equal(x["heightmap"], y["heightmap"])
    assert not np.array_equal(expected[0]["motion"], first_a[0]["motion"])


def test_seed_changes_the_order(prepared):
    _, config = prepared
    other = tiny_config("tokenizer", str(config.data.root), "--config.data.shuffle_seed=7")
    x = next(input_pipeline.make_train_iterator(config, "tokenizer", 4, 0, 1))["motion"]
    y = next(input_pipeline.make_train_iterator(other, "tokenizer", 4, 0, 1))["motion"]
    assert not np.array_equal(x, y)


def test_host_shards_are_disjoint_and_cover():
    shards = [set(input_pipeline.host_shard(23, i, 3).tolist()) for i in range(3)]
    assert set.union(*shards) == set(range(23))
    assert sum(len(s) for s in shards) == 23


def test_two_hosts_see_different_windows(prepared):
    _, config = prepared
    records, loader = input_pipeline.make_source(config, "tokenizer", "train")
    seen = []
    for host in range(2):
        it = input_pipeline.make_train_iterator(config, "tokenizer", 1, host, 2)
        n = len(input_pipeline.host_shard(len(records), host, 2))
        seen.append({next(it)["motion"].tobytes() for _ in range(n)})
    assert not seen[0] & seen[1]
    every = {loader(i)["motion"][None].tobytes() for i in range(len(records))}
    assert seen[0] | seen[1] == every


def test_eval_iterator_pads_to_fixed_shapes(prepared):
    _, config = prepared
    batches = list(input_pipeline.make_eval_iterator(config, "tokenizer", 4))
    assert all(b["motion"].shape == (4, 80, 263) for b in batches)
    weights = np.concatenate([b["weight"] for b in batches])
    val_windows = len(input_pipeline.window_records(cache.MotionCache(cache.part_dir(config, "motion")), "val", 80, 4))
    assert weights.sum() == val_windows and len(weights) % 4 == 0


@pytest.mark.slow
@pytest.mark.multiprocess
def test_worker_processes_give_the_same_batches_and_resume(prepared):
    """grain worker processes re-import scemos_jax and jax (tens of seconds on the shared 2 cores)."""
    _, config = prepared
    workers = tiny_config("tokenizer", str(config.data.root), "--config.data.num_workers=1")
    a, b = input_pipeline.make_train_iterator(workers, "tokenizer", 4), input_pipeline.make_train_iterator(config, "tokenizer", 4)
    for x, y in zip(_take(a, 2), _take(b, 2)):
        np.testing.assert_array_equal(x["heightmap"], y["heightmap"])
    state = a.get_state()
    expected = _take(a, 2)
    resumed = input_pipeline.make_train_iterator(workers, "tokenizer", 4)
    resumed.set_state(state)
    for x, y in zip(expected, _take(resumed, 2)):
        np.testing.assert_array_equal(x["motion"], y["motion"])
