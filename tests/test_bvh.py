"""BVH export: fit on fixed bones, write, parse back, forward kinematics within 1 mm of the fit."""

from __future__ import annotations

import numpy as np
import pytest

import conftest
from scemos_jax.errors import DataError
from scemos_jax.skeleton import JOINT_NAMES
from scemos_jax.viz import bvh


@pytest.fixture(scope="module")
def walk():
    return conftest.walking_joints((0.5, 0.5), (2.5, 3.0), 40, fps=30.0).astype(np.float64)


def test_zxy_euler_round_trip():
    rng = np.random.default_rng(0)
    angles = rng.uniform(-1.4, 1.4, size=(200, 3))
    m = bvh.channels_to_matrix(np.degrees(angles), "ZXY")
    back = bvh.matrix_to_zxy(m)
    np.testing.assert_allclose(bvh.channels_to_matrix(np.degrees(back), "ZXY"), m, atol=1e-12)
    np.testing.assert_allclose(back, angles, atol=1e-9)


def test_write_parse_fk_reproduces_fit_within_1mm(walk, tmp_path):
    path = str(tmp_path / "walk.bvh")
    fit = bvh.write_bvh(path, walk, fps=30.0)
    parsed = bvh.parse_bvh(path)
    assert parsed.names[0] == "pelvis" and sorted(parsed.names) == sorted(JOINT_NAMES)
    assert parsed.channels[0] == bvh.ROOT_CHANNELS and abs(parsed.frame_time - 1 / 30) < 1e-7
    fk = bvh.bvh_joints_in_smpl_order(parsed)
    assert fk.shape == walk.shape
    assert np.abs(fk - fit.joints).max() < 1e-3  # metres: the file reproduces the fit within 1 mm
    # The walk has non-rigid bones (a hand-made rig), so the fixed-length fit is close but not exact.
    assert 0.0 < fit.error_mm["mean"] < 30.0 and fit.error_mm["max"] >= fit.error_mm["mean"]


def test_rigid_motion_fits_exactly(tmp_path):
    from scemos_jax.kinematics import bone_offsets, forward_kinematics
    rng = np.random.default_rng(1)
    offsets = np.asarray(bone_offsets(conftest.walking_joints((0, 0), (1, 1), 10)[None].astype(np.float64)))[0]
    from scemos_jax.rotations import axis_angle_to_matrix
    rots = axis_angle_to_matrix(rng.normal(scale=0.4, size=(12, 22, 3)))
    joints = forward_kinematics(rots, rng.normal(size=(12, 3)) + [0, 1, 0], offsets)
    fit = bvh.write_bvh(str(tmp_path / "rigid.bvh"), joints, fps=10.0)
    assert fit.error_mm["max"] < 1e-6
    fk = bvh.bvh_joints_in_smpl_order(bvh.parse_bvh(str(tmp_path / "rigid.bvh")))
    assert np.abs(fk - joints).max() < 1e-3


def test_parse_reports_broken_file(tmp_path):
    p = tmp_path / "bad.bvh"
    p.write_text("HIERARCHY\nROOT pelvis\n{\n  OFFSET 0 0\n")
    with pytest.raises(DataError, match="bad.bvh"):
        bvh.parse_bvh(str(p))
