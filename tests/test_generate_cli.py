"""`scemos generate` end to end on the tiny dataset with a tiny random-weight workdir (MiniLM text)."""

from __future__ import annotations

import pathlib
import subprocess
import sys

import imageio.v3 as iio
import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import generate_workdir as gw  # noqa: E402

from scemos_jax.viz.bvh import bvh_joints_in_smpl_order, parse_bvh  # noqa: E402


def test_cli_writes_npz_bvh_mp4(tiny_dataset, tmp_path):
    from scemos_jax import cli

    w = gw.write_tiny_workdir(tmp_path / "W", data_root=tiny_dataset)
    out = tmp_path / "out"
    code = cli.main(["generate", "--workdir", str(w), "--text", "walk to the blue sofa", "--text", "stand still",
                     "--frames", "16", "--out-fps", "20", "--seed", "3", "--strip", "--out", str(out)])
    assert code == 0
    npz = out / "room_c_seed3.npz"  # the first (only) test scene of the tiny dataset
    with np.load(npz, allow_pickle=False) as d:
        joints = d["joints"]
        assert joints.shape == (31, 22, 3) and np.isfinite(joints).all()  # 1.5 s: 16 frames at 10 fps, 31 at 20
        assert float(d["fps"]) == 20.0 and str(d["scene"]) == "room_c" and int(d["seed"]) == 3
        assert str(d["text"]) == "walk to the blue sofa | stand still"
    fk = bvh_joints_in_smpl_order(parse_bvh(str(out / "room_c_seed3.bvh")))
    assert fk.shape == joints.shape
    assert (out / "room_c_seed3.mp4").stat().st_size > 1000
    strip = iio.imread(out / "room_c_seed3.png")
    assert strip.shape[:2] == (2 * 640, 2 * 1280)  # four frames of the video's size, two per row


def test_cli_error_is_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "scemos_jax", "generate", "--workdir", str(tmp_path / "none"),
                           "--text", "walk", "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "workdir not found" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
