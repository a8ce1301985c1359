"""`scemos synth --train-sequences-per-scene`: more sequences in train rooms only, the others unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from scemos_jax.sources.procedural.world import make_scene, scene_tasks, split_scenes
from scemos_jax.errors import ScemosError


def test_train_rooms_get_more_sequences_and_keep_their_first_ones():
    splits = split_scenes(10, seed=3)
    base = scene_tasks(3, splits, 2, None, 12.0)
    more = scene_tasks(3, splits, 2, 5, 12.0)
    assert [t[2] for t in base] == [2] * 10
    assert [t[2] for t in more] == [5 if s == "train" else 2 for s in splits]
    i = splits.index("train")
    small = make_scene((i, base[i][1], 1, 12.0))
    large = make_scene((i, more[i][1], 2, 12.0))
    assert [s["id"] for s in large["sequences"]][:1] == [s["id"] for s in small["sequences"]]
    np.testing.assert_array_equal(large["sequences"][0]["joints"], small["sequences"][0]["joints"])
    assert len(large["sequences"]) == 2
    with pytest.raises(ScemosError, match="train-sequences-per-scene"):
        scene_tasks(3, splits, 2, 0, 12.0)


def test_extra_train_rooms_leave_the_first_rooms_and_their_split_unchanged():
    splits = split_scenes(10, seed=3)
    more = split_scenes(10, seed=3, extra_train_scenes=4)
    assert more == splits + ["train"] * 4
    base = scene_tasks(3, splits, 1, None, 12.0)
    extra = scene_tasks(3, more, 1, None, 12.0)
    assert len(extra) == 14
    i = splits.index("test")
    a, b = make_scene(base[i]), make_scene(extra[i])
    np.testing.assert_array_equal(a["mesh"].vertices, b["mesh"].vertices)
    np.testing.assert_array_equal(a["sequences"][0]["joints"], b["sequences"][0]["joints"])


def test_extra_train_rooms_are_written_as_train(tmp_path):
    from scemos_jax.dataset.reader import open_dataset
    from scemos_jax.sources.procedural.world import synthesize

    path = synthesize(str(tmp_path / "d"), num_scenes=3, seed=5, sequences_per_scene=1, workers=1,
                      progress=False, max_seconds=12.0, extra_train_scenes=1)
    ds = open_dataset(path)
    assert ds.info["extra_train_scenes"] == 1
    assert "scene_0003" in ds.splits["train"]
    assert sum(len(v) for v in ds.splits.values()) == 4
    with pytest.raises(ScemosError, match="extra-train-scenes"):
        synthesize(str(tmp_path / "e"), num_scenes=3, extra_train_scenes=-1, workers=1, progress=False)
