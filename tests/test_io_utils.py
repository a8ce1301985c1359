"""The shared atomic writers: whole files only, the usual file mode, no temporary left behind."""

from __future__ import annotations

import os

import numpy as np
import pytest

from scemos_jax.io_utils import atomic_path, atomic_save_npz, atomic_write_json, atomic_write_text


def _mode(path) -> int:
    return os.stat(path).st_mode & 0o777


def test_files_get_the_umask_mode_not_0600(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.txt", "hi")
        atomic_write_json(tmp_path / "sub" / "b.json", {"b": 1, "a": [1.5]})
        atomic_save_npz(tmp_path / "c.npz", {"x": np.arange(3)})
        with atomic_path(tmp_path / "d.png") as tmp:
            assert tmp.endswith(".png") and os.path.exists(tmp)
            with open(tmp, "wb") as f:
                f.write(b"png")
    finally:
        os.umask(old)
    for name in ("a.txt", "sub/b.json", "c.npz", "d.png"):
        assert _mode(tmp_path / name) == 0o644, name
    assert (tmp_path / "sub" / "b.json").read_text() == '{\n "a": [\n  1.5\n ],\n "b": 1\n}\n'
    assert sorted(os.listdir(tmp_path)) == ["a.txt", "c.npz", "d.png", "sub"]


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "t.json"
    atomic_write_text(target, "old")
    with pytest.raises(ValueError):
        atomic_write_json(target, {"x": float("nan")})
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            with open(tmp, "w") as f:
                f.write("half")
            raise RuntimeError("writer failed")
    with pytest.raises(ValueError):
        atomic_save_npz(tmp_path / "o.npz", {"x": np.array([object()])})  # never pickles
    assert target.read_text() == "old"
    assert os.listdir(tmp_path) == ["t.json"]
