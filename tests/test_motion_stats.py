"""Normalisation statistics: group-averaged std, float64 merging, atomic .npz files, clear errors."""

from __future__ import annotations

import os

import jax.numpy as jnp
import numpy as np
import pytest

from scemos_jax.errors import DataError
from scemos_jax.motion import NormStats, compute_stats, layout
from scemos_jax.motion.normalize import MIN_STD, ROOT_FEATURE_BIAS, denormalize, load_stats, normalize, save_stats


@pytest.fixture(scope="session")
def arrays():
    rng = np.random.default_rng(0)
    scale = rng.uniform(0.1, 3.0, size=layout.FEATURE_DIM)
    out = [(rng.normal(size=(n, layout.FEATURE_DIM)) * scale + 100.0).astype(np.float32) for n in (7, 50, 333)]
    for a in out:
        a[:, layout.CONTACTS] = 1.0  # a constant group
    return out


ROOT_GROUPS = ("root_yaw_vel", "root_planar_vel", "root_height")


@pytest.mark.parametrize("bias", [1.0, ROOT_FEATURE_BIAS])
def test_stats_match_numpy_reference(arrays, bias):
    stats = compute_stats(iter(arrays), bias)  # any iterable, consumed once
    cat = np.concatenate(arrays).astype(np.float64)
    np.testing.assert_allclose(stats.mean, cat.mean(0), rtol=1e-6)
    ref_std = cat.std(0)
    for name, group in layout.GROUPS.items():
        expected = max(ref_std[group].mean() / (bias if name in ROOT_GROUPS else 1.0), MIN_STD)
        np.testing.assert_allclose(stats.std[group], expected, rtol=1e-5, err_msg=name)
    assert stats.std[layout.CONTACTS].max() == np.float32(MIN_STD)  # floored, still finite
    assert stats.mean.dtype == np.float32 and stats.std.shape == (layout.FEATURE_DIM,)


def test_batched_arrays_count_every_frame(arrays):
    a = np.stack([arrays[1], arrays[1][::-1]])  # (2, 50, 263)
    np.testing.assert_allclose(compute_stats([a]).mean, compute_stats([arrays[1]]).mean, rtol=1e-6)
    with pytest.raises(ValueError, match="263"):
        compute_stats([np.zeros((4, 10))])
    with pytest.raises(ValueError, match="no frames"):
        compute_stats([])
    with pytest.raises(ValueError, match="root_bias"):
        compute_stats(arrays, root_bias=0.0)


def test_root_bias_scales_only_the_normalised_root(arrays):
    plain, biased = compute_stats(arrays, 1.0), compute_stats(arrays)
    z_plain, z_biased = normalize(arrays[2], plain), normalize(arrays[2], biased)
    root = slice(layout.ROOT_YAW_VEL.start, layout.ROOT_HEIGHT.stop)
    np.testing.assert_allclose(z_biased[:, root], ROOT_FEATURE_BIAS * z_plain[:, root], rtol=1e-4, atol=1e-4)
    np.testing.assert_array_equal(z_biased[:, root.stop:], z_plain[:, root.stop:])
    np.testing.assert_allclose(denormalize(z_biased, biased), arrays[2], rtol=1e-5, atol=1e-4)


def test_normalize_inverts_and_works_in_jax(arrays):
    stats = compute_stats(arrays)
    z = normalize(arrays[2], stats)
    np.testing.assert_allclose(z[:, layout.RIC].std(), 1.0, rtol=0.2)
    np.testing.assert_allclose(denormalize(z, stats), arrays[2], rtol=1e-5, atol=1e-4)
    zj = stats.normalize(jnp.asarray(arrays[2]))
    np.testing.assert_allclose(zj, z, atol=1e-4)


def test_save_load_round_trip_is_atomic(arrays, tmp_path):
    stats = compute_stats(arrays)
    path = tmp_path / "sub" / "stats.npz"
    save_stats(path, stats)
    assert sorted(os.listdir(path.parent)) == ["stats.npz"]  # no temporary file left behind
    back = load_stats(path)
    np.testing.assert_array_equal(back.mean, stats.mean)
    np.testing.assert_array_equal(back.std, stats.std)
    assert isinstance(back, NormStats)


def test_load_errors_name_the_file(tmp_path):
    missing = tmp_path / "nope.npz"
    with pytest.raises(DataError, match="nope.npz.*not found"):
        load_stats(missing)
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip")
    with pytest.raises(DataError, match="garbage.npz"):
        load_stats(garbage)
    cases = {
        "short.npz": dict(mean=np.zeros(10, np.float32), std=np.ones(263, np.float32), layout_version=1),
        "version.npz": dict(mean=np.zeros(263, np.float32), std=np.ones(263, np.float32), layout_version=99),
        "nan.npz": dict(mean=np.full(263, np.nan, np.float32), std=np.ones(263, np.float32), layout_version=1),
        "zero.npz": dict(mean=np.zeros(263, np.float32), std=np.zeros(263, np.float32), layout_version=1),
        "lacking.npz": dict(mean=np.zeros(263, np.float32)),
    }
    messages = {"short.npz": "shape", "version.npz": "layout v99", "nan.npz": "non-finite",
                "zero.npz": "non-positive", "lacking.npz": "lack"}
    for name, content in cases.items():
        np.savez(tmp_path / name, **content)
        with pytest.raises(DataError, match=messages[name]) as err:
            load_stats(tmp_path / name)
        assert name in str(err.value)
