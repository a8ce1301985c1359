"""The tokenizer's loss on the integrated root: zero when perfect, linear in the drift a bias causes
(checked against the evaluation's float64 host decoder and root-drift metric), finite gradients;
the stats' root feature bias keys the motion cache."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from scemos_jax import configs
from scemos_jax.features import cache
from scemos_jax.errors import ScemosError
from scemos_jax.evaluate import metrics
from scemos_jax.models.losses import root_trajectory_terms, tokenizer_loss
from scemos_jax.motion import MotionOrigin, joints_from_features, layout

B, T, FPS = 2, 80, 10.0
FWD = layout.ROOT_PLANAR_VEL.start + 1  # the body-frame forward velocity channel
YAW = layout.ROOT_YAW_VEL.start


class EchoModel:
    """Stands in for the VQ-VAE: the reconstruction is the input plus variables["offset"], so the loss
    alone is under test."""

    scene_repr = "none"

    def apply(self, variables, motion, scene, mask, train=False):
        aux = {"commit_loss": jnp.float32(0.0), "perplexity": jnp.float32(1.0), "usage": jnp.float32(1.0)}
        return motion + variables["offset"], aux


ECHO = EchoModel()


@functools.lru_cache(maxsize=None)
def jitted_loss(weights: tuple):
    return jax.jit(functools.partial(tokenizer_loss, ECHO, train=False, fps=FPS, **dict(weights)))


@pytest.fixture(scope="module")
def window():
    """Normalised features of a walk with turns, and the stats that produced them."""
    rng = np.random.default_rng(0)
    mean = rng.normal(size=layout.FEATURE_DIM).astype(np.float32) * 0.1
    std = rng.uniform(0.2, 2.0, size=layout.FEATURE_DIM).astype(np.float32)
    raw = rng.normal(size=(B, T, layout.FEATURE_DIM)).astype(np.float32)
    raw[..., YAW] = 0.4 * np.sin(np.linspace(0, 6, T))  # rad/s
    raw[..., FWD] = 1.2  # m/s
    z = (raw - mean) / std
    return z.astype(np.float32), mean, std


def host_drift_m(pred_z, true_z, mean, std):
    """Root drift of the two windows from one origin, as the evaluation (Table 2) measures it."""
    origin = MotionOrigin(np.float64(0.0), np.float64(0.0), np.float64(0.0))
    p = joints_from_features(np.asarray(pred_z, np.float64) * std + mean, origin, FPS)
    t = joints_from_features(np.asarray(true_z, np.float64) * std + mean, origin, FPS)
    return metrics.root_drift_mm(p, t) / 1e3


def loss_of(recon, target, mean, std, **weights):
    batch = {"motion": jnp.asarray(target), "norm_mean": jnp.asarray(np.broadcast_to(mean, (B, len(mean)))),
             "norm_std": jnp.asarray(np.broadcast_to(std, (B, len(std))))}
    variables = {"codebook": {}, "offset": jnp.asarray(recon) - jnp.asarray(target)}
    loss, (m, _) = jitted_loss(tuple(sorted(weights.items())))(variables, batch, jax.random.key(0))
    return float(loss), m


TERMS = jax.jit(root_trajectory_terms, static_argnums=5)
GRAD = jax.jit(jax.grad(lambda r, t, m, mu, sd: sum(root_trajectory_terms(r, t, m, mu, sd, FPS))))
FULL = jnp.ones((B, T))


def test_perfect_reconstruction_has_zero_root_loss_and_finite_gradients(window):
    z, mean, std = window
    pos, yaw = TERMS(z, z, FULL, mean, std, FPS)
    assert float(pos) == 0.0 and float(yaw) == 0.0
    assert np.isfinite(np.asarray(GRAD(z, z, FULL, mean, std))).all()
    biased = z.copy()
    biased[..., FWD] += 0.1
    g = np.asarray(GRAD(biased, z, FULL, mean, std))
    assert np.isfinite(g).all() and np.abs(g[..., FWD]).sum() > 0
    assert np.abs(g[..., layout.ROOT_HEIGHT.start:]).max() == 0  # only the integrated channels


def test_a_velocity_bias_raises_the_loss_by_the_drift_it_causes(window):
    z, mean, std = window
    straight = z.copy()
    straight[..., YAW] = -mean[YAW] / std[YAW]  # no turning: the error keeps one direction
    rises = []
    for bias in (0.05, 0.1, 0.2):
        pred = straight.copy()
        pred[..., FWD] += bias
        drift = host_drift_m(pred, straight, mean, std)
        # The position error grows as bias·σ·t/fps along the walk; the metric is its window mean.
        assert drift == pytest.approx(bias * std[FWD] * (T - 1) / 2 / FPS, rel=1e-4)
        pos, _ = TERMS(pred, straight, FULL, mean, std, FPS)
        assert float(pos) == pytest.approx(drift, rel=1e-4)
        rises.append(float(pos))
    np.testing.assert_allclose(np.array(rises) / rises[0], [1.0, 2.0, 4.0], rtol=1e-4)  # linear in the bias
    # With turns the drift is the integrated error vector's length; the loss adds λ · that drift.
    pred = z.copy()
    pred[..., FWD] += 0.1
    zero, _ = loss_of(z, z, mean, std, lambda_rec=0.0, lambda_vel=0.0, beta=0.0, lambda_root_pos=2.0)
    loss, m = loss_of(pred, z, mean, std, lambda_rec=0.0, lambda_vel=0.0, beta=0.0, lambda_root_pos=2.0)
    assert zero == 0.0
    assert loss == pytest.approx(2.0 * host_drift_m(pred, z, mean, std), rel=1e-4)
    assert float(m["root_pos_m"]) == pytest.approx(loss / 2.0, rel=1e-6)


def test_a_yaw_bias_counts_its_heading_error_and_the_drift(window):
    z, mean, std = window
    pred = z.copy()
    pred[..., YAW] += 0.02
    _, m = loss_of(pred, z, mean, std, lambda_root_pos=1.0, lambda_root_yaw=1.0)
    assert float(m["root_yaw_rad"]) == pytest.approx(0.02 * std[YAW] * (T - 1) / 2 / FPS, rel=1e-3)
    assert float(m["root_pos_m"]) == pytest.approx(host_drift_m(pred, z, mean, std), rel=1e-3)
    assert float(m["root_pos_m"]) > 0


def test_masked_frames_do_not_count(window):
    z, mean, std = window
    pred = z.copy()
    pred[:, T // 2:, FWD] += 1.0  # errors only after the valid part
    mask = jnp.asarray(np.arange(T)[None, :] <= T // 2, jnp.float32).repeat(B, 0)
    pos, yaw = TERMS(pred, z, mask, mean, std, FPS)
    assert float(pos) == 0.0 and float(yaw) == 0.0  # frame T/2's position does not yet see its velocity


def test_root_terms_need_the_stats_only_when_weighted(window):
    z, _, _ = window
    batch, variables = {"motion": jnp.asarray(z)}, {"codebook": {}, "offset": jnp.zeros_like(z)}
    loss, (m, _) = jitted_loss(())(variables, batch, jax.random.key(0))
    assert "root_pos_m" not in m and float(loss) == 0.0
    with pytest.raises(ScemosError, match="norm_std"):
        jitted_loss((("lambda_root_pos", 1.0),))(variables, batch, jax.random.key(0))


def test_root_feature_bias_keys_the_motion_cache():
    config = configs.load_config("tokenizer:tiny")
    assert float(config.data.root_feature_bias) == 5.0
    new = cache.part_key(config, "motion", identity="world")
    config.data.root_feature_bias = 1.0
    plain = cache.part_inputs(config, "motion", identity="world")
    assert "root_feature_bias" not in plain  # bias 1 is what a cache from before the option holds
    assert cache.hash_inputs(plain) != new
