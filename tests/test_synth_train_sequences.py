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
