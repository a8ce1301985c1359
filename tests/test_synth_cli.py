"""`scemos synth` end to end on 3 scenes: valid dataset, every split non-empty, a person's gait in
what it wrote, refused sequences named, same bytes for any worker count."""

import json
import os

import numpy as np
import pytest

from scemos_jax.cli import main
from scemos_jax.dataset import open_dataset, validate_dataset
from scemos_jax.sources.procedural import world
from scemos_jax.sources.procedural.gait import RANGES, gait_figures, gait_problems, strides
from scemos_jax.sources.procedural.sequences import Rejected
from scemos_jax.sources.procedural.world import split_scenes


@pytest.fixture(scope="session")
def two_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    a, b = str(root / "a"), str(root / "b")
    assert main(["synth", "--out", a, "--scenes", "3", "--seed", "1", "--workers", "2",
                 "--sequences-per-scene", "2", "--max-seconds", "15", "--no-progress"]) == 0
    assert main(["synth", "--out", b, "--scenes", "3", "--seed", "1", "--workers", "1",
                 "--sequences-per-scene", "2", "--max-seconds", "15", "--no-progress"]) == 0
    return a, b


def test_cli_writes_a_valid_dataset(two_runs):
    a, _ = two_runs
    assert validate_dataset(a) == []
    ds = open_dataset(a)
    meta = json.load(open(os.path.join(a, "dataset.json")))
    assert all(len(meta["splits"].get(s, [])) == 1 for s in ("train", "val", "test"))
    seqs = list(ds.sequences())
    assert len(seqs) >= 3
    for s in seqs:
        assert s.joints.shape[1:] == (22, 3) and s.fps == 30.0 and len(s.annotations) >= 2


def test_same_seed_same_bytes_any_worker_count(two_runs):
    a, b = two_runs
    for rel in ("motions/joints.npy", "motions/sequences.json", "dataset.json"):
        assert open(os.path.join(a, rel), "rb").read() == open(os.path.join(b, rel), "rb").read()


def test_existing_output_is_refused_without_overwrite(two_runs, capsys):
    a, _ = two_runs
    assert main(["synth", "--out", a, "--scenes", "3", "--no-progress"]) == 2
    assert "already exists" in capsys.readouterr().err


def test_split_is_70_10_20_and_never_empty():
    s = split_scenes(100, 0)
    assert (s.count("train"), s.count("val"), s.count("test")) == (70, 10, 20)
    s3 = split_scenes(3, 0)
    assert sorted(s3) == ["test", "train", "val"]


def test_written_motions_walk_like_a_person(two_runs):
    a, _ = two_runs
    pooled = {}
    for seq in open_dataset(a).sequences():
        joints = np.asarray(seq.joints, np.float64)                 # as stored: float32
        assert gait_problems(gait_figures(joints, seq.fps, seq.annotations)) == [], seq.id
        for k, v in strides(joints, seq.fps).items():
            pooled.setdefault(k, []).extend(v)
    assert len(pooled["speed"]) >= 10
    for k, (lo, hi) in RANGES.items():
        assert lo <= np.mean(pooled[k]) <= hi, k


def test_a_refused_sequence_is_named(tmp_path, monkeypatch, capsys):
    def bad_gait(*args, **kwargs):
        raise Rejected("gait stance_share 75.00 % outside 55..70 %")
    monkeypatch.setattr(world, "make_sequence", bad_gait)
    world.synthesize(str(tmp_path / "d"), num_scenes=1, sequences_per_scene=1, workers=1, progress=False)
    err = capsys.readouterr().err
    assert "scene_0000_seq00 not written" in err and "stance_share 75.00 %" in err
