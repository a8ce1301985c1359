"""Torch-exact bicubic resizing and adaptive average pooling, checked against torch itself."""

import numpy as np
import pytest
import torch

import jax.numpy as jnp

from scemos_jax.encoders.bicubic import bicubic_matrix, resize_bicubic
from scemos_jax.encoders.pooling import adaptive_avg_pool2d, masked_mean
from scemos_jax.errors import ScemosError

CASES = [
    ((4, 4), dict(size=(3, 3))),
    ((4, 4), dict(size=(5, 5))),
    ((37, 37), dict(size=(16, 16))),  # dinov2 518-px grid run at 224
    ((4, 5), dict(size=(7, 9))),
    ((16, 16), dict(size=(16, 16))),
    ((4, 4), dict(scale_factor=(3.1 / 4, 5.1 / 4))),  # the original DINOv2's +0.1 offset
    ((37, 37), dict(scale_factor=(16.1 / 37, 16.1 / 37))),
]


def _torch(x, antialias, **kw):
    t = torch.from_numpy(x.transpose(0, 3, 1, 2))
    return torch.nn.functional.interpolate(t, mode="bicubic", align_corners=False, antialias=antialias, **kw).numpy().transpose(0, 2, 3, 1)


@pytest.mark.parametrize("antialias", [False, True])
@pytest.mark.parametrize("shape,kw", CASES)
def test_resize_matches_torch(shape, kw, antialias):
    x = np.random.default_rng(0).normal(size=(2, *shape, 3)).astype(np.float32)
    ref = _torch(x, antialias, **kw)
    out = np.asarray(resize_bicubic(jnp.asarray(x), antialias=antialias, **kw))
    assert out.shape == ref.shape
    np.testing.assert_allclose(out, ref, atol=1e-5, rtol=0)


def test_differs_from_jax_image_resize():
    """The reason this module exists: jax.image.resize's cubic is not torch's."""
    import jax

    x = np.random.default_rng(1).normal(size=(1, 37, 37, 2)).astype(np.float32)
    ours = np.asarray(resize_bicubic(jnp.asarray(x), size=(16, 16)))
    theirs = np.asarray(jax.image.resize(jnp.asarray(x), (1, 16, 16, 2), "bicubic"))
    assert np.abs(ours - theirs).max() > 1e-3


def test_rows_sum_to_one():
    for aa in (False, True):
        m = bicubic_matrix(37, 16, antialias=aa)
        np.testing.assert_allclose(m.sum(1), 1.0, atol=1e-12)


def test_bad_arguments():
    with pytest.raises(ScemosError):
        resize_bicubic(jnp.zeros((1, 4, 4, 1)))
    with pytest.raises(ScemosError):
        bicubic_matrix(0, 3)


@pytest.mark.parametrize("size,out", [((16, 16), (7, 7)), ((37, 37), (7, 7)), ((5, 9), (3, 4)), ((7, 7), (7, 7))])
def test_adaptive_avg_pool_matches_torch(size, out):
    x = np.random.default_rng(2).normal(size=(2, *size, 5)).astype(np.float32)
    ref = torch.nn.functional.adaptive_avg_pool2d(torch.from_numpy(x.transpose(0, 3, 1, 2)), out).numpy().transpose(0, 2, 3, 1)
    np.testing.assert_allclose(np.asarray(adaptive_avg_pool2d(jnp.asarray(x), *out)), ref, atol=1e-6)


def test_masked_mean():
    f = np.arange(12, dtype=np.float32).reshape(1, 4, 3)
    m = np.array([[True, True, False, False]])
    np.testing.assert_allclose(np.asarray(masked_mean(jnp.asarray(f), jnp.asarray(m))), f[0, :2].mean(0)[None])
