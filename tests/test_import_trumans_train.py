"""A TRUMANS-layout folder imports, validates, and trains a tiny tokenizer for a few steps."""

from __future__ import annotations

import json
import math

import pytest

from scemos_jax.cli import main
from trumans_fixture import write_trumans_release

pytestmark = pytest.mark.slow


def test_imported_trumans_trains_a_tiny_tokenizer(tmp_path):
    src, data, work = tmp_path / "TRUMANS", tmp_path / "data", tmp_path / "W"
    write_trumans_release(str(src), scale=4)  # long enough for 80-frame windows at 10 fps
    assert main(["import-trumans", str(src), "--out", str(data), "--fps", "30",
                 "--frame-index", "frame_id"]) == 0
    assert main(["check-data", str(data)]) == 0
    overrides = [f"--config.data.root={data}", "--config.total_steps=3", "--config.checkpoint_every=3"]
    assert main(["prepare", "--config", "experiments/tokenizer.py:tiny", *overrides]) == 0
    assert main(["train", "--config", "experiments/tokenizer.py:tiny", "--workdir", str(work), *overrides]) == 0
    records = [json.loads(line) for line in (work / "metrics.jsonl").read_text().splitlines() if line.strip()]
    assert [r["step"] for r in records] == [1, 2, 3]
    assert all(math.isfinite(r["loss"]) for r in records)
