"""The EMA quantiser against a float64 numpy reference; straight-through gradients; statistics."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from scemos_jax.models.quantizer import (VectorQuantizer, code_statistics, ema_codebook_update,
                                         nearest_codes, sample_reset_indices)

K, D, N = 16, 8, 40
DECAY, EPS, FRACTION = 0.99, 1e-5, 0.02


def numpy_ema_step(codebook, embed_sum, cluster_size, x, w, reset_idx):
    """Independent float64 reference of one EMA step with Laplace smoothing and dead-code reset."""
    d2 = ((x[:, None, :] - codebook[None, :, :]) ** 2).sum(-1)
    assign = d2.argmin(1)
    counts = np.zeros(K)
    sums = np.zeros((K, D))
    for i, k in enumerate(assign):
        counts[k] += w[i]
        sums[k] += w[i] * x[i]
    cs = DECAY * cluster_size + (1 - DECAY) * counts
    es = DECAY * embed_sum + (1 - DECAY) * sums
    n = cs.sum()
    smoothed = (cs + EPS) / (n + K * EPS) * n
    cb = es / smoothed[:, None]
    share = n / K
    dead = cs < FRACTION * share
    for k in np.flatnonzero(dead):
        cb[k] = x[reset_idx[k]]
        es[k] = share * x[reset_idx[k]]
        cs[k] = share
    return assign, cb, es, cs, dead


@pytest.fixture(scope="module")
def state():
    rng = np.random.default_rng(0)
    codebook = rng.normal(size=(K, D))
    # Half the codes were well used, a quarter rarely, a quarter are about to die: both branches run.
    cluster = np.select([np.arange(K) < K // 2, np.arange(K) < 3 * K // 4], [50.0, 1.0], 0.1)
    return codebook, codebook * cluster[:, None], cluster, rng.normal(size=(N, D)), (rng.random(N) > 0.2) * 1.0


def test_ema_update_and_dead_code_reset_match_numpy(state):
    codebook, embed_sum, cluster, x, w = state
    reset_idx = np.random.default_rng(1).integers(0, N, K)
    assign_ref, cb_ref, es_ref, cs_ref, dead = numpy_ema_step(codebook, embed_sum, cluster, x, w, reset_idx)
    jstate = {"codebook": jnp.asarray(codebook, jnp.float32), "embed_sum": jnp.asarray(embed_sum, jnp.float32),
              "cluster_size": jnp.asarray(cluster, jnp.float32)}
    assign = nearest_codes(jnp.asarray(x, jnp.float32), jstate["codebook"])
    np.testing.assert_array_equal(np.asarray(assign), assign_ref)
    new = ema_codebook_update(jstate, jnp.asarray(x, jnp.float32), jnp.asarray(w, jnp.float32), assign,
                              jnp.asarray(reset_idx), DECAY, EPS, FRACTION)
    assert dead.any() and (~dead).any()
    np.testing.assert_allclose(np.asarray(new["codebook"]), cb_ref, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(np.asarray(new["embed_sum"]), es_ref, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(np.asarray(new["cluster_size"]), cs_ref, rtol=1e-5)


def test_rare_but_used_code_is_kept_while_an_unused_one_is_reseeded():
    """64 tokens a batch over 16 codes (a share of 4): code 14 is chosen once every 5 batches (5 % of
    the share; an absolute threshold of 1 would reset it every step), code 15 never."""
    k, d, tokens, steps = 16, 4, 64, 400
    centers = np.random.default_rng(0).normal(size=(k, d)) * 3.0
    step = jax.jit(lambda st, x, a, r: ema_codebook_update(st, x, jnp.ones((tokens,)), a, r, DECAY, EPS, FRACTION))
    state = {"codebook": jnp.asarray(centers + 1.0, jnp.float32), "embed_sum": jnp.zeros((k, d)),
             "cluster_size": jnp.zeros((k,))}
    rng = np.random.default_rng(1)
    resets_15, prev_15 = 0, None
    for t in range(steps):
        assign = np.arange(tokens) % 14
        if t % 5 == 0:
            assign[0] = 14
        x = centers[assign] + 0.01 * rng.normal(size=(tokens, d))
        state = step(state, jnp.asarray(x, jnp.float32), jnp.asarray(assign), jnp.asarray(rng.integers(0, tokens, k)))
        cb = np.asarray(state["codebook"])
        assert np.abs(cb[14] - centers[14]).max() < 0.05, f"the rare code was reset at step {t}"
        if prev_15 is not None and np.abs(cb[15] - prev_15).max() > 1e-3:
            resets_15 += 1
        prev_15 = cb[15]
    assert resets_15 >= 1
    cluster = np.asarray(state["cluster_size"])
    assert cluster[14] < 1.0  # rare by the old absolute rule's measure, kept by the relative one


def test_reset_indices_only_pick_valid_rows():
    w = jnp.zeros((N,)).at[jnp.array([3, 7, 11])].set(1.0)
    idx = np.asarray(sample_reset_indices(jax.random.key(0), w, 200))
    assert set(idx.tolist()) <= {3, 7, 11} and len(set(idx.tolist())) == 3


def test_module_updates_codebook_only_when_training_and_mutable(state):
    codebook, _, _, x, _ = state
    vq = VectorQuantizer(K, D, DECAY, EPS, FRACTION)
    z = jnp.asarray(x, jnp.float32).reshape(2, N // 2, D)
    variables = vq.init(jax.random.key(0), z)
    # Not mutable or not training: the collection is unchanged.
    _, st = vq.apply(variables, z, train=False, mutable=["codebook"])
    np.testing.assert_array_equal(np.asarray(st["codebook"]["codebook"]), np.asarray(variables["codebook"]["codebook"]))
    vq.apply(variables, z, train=True)  # no mutable collection: the update is skipped, no error
    (_, codes, _), st = vq.apply(variables, z, train=True, mutable=["codebook"], rngs={"reset": jax.random.key(3)})
    cb0 = {k: jnp.asarray(v) for k, v in variables["codebook"].items()}
    # The module draws its own reset rows (from the "reset" stream); any rows give the same live codes.
    want = ema_codebook_update(cb0, z.reshape(N, D), jnp.ones((N,)), codes.reshape(-1), jnp.zeros((K,), jnp.int32),
                               DECAY, EPS, FRACTION)
    counts = np.bincount(np.asarray(codes).reshape(-1), minlength=K)
    ema = DECAY * np.asarray(cb0["cluster_size"]) + (1 - DECAY) * counts
    live = ema >= FRACTION * ema.sum() / K
    got = {k: np.asarray(v) for k, v in st["codebook"].items()}
    assert live.any() and (~live).any()
    np.testing.assert_allclose(got["codebook"][live], np.asarray(want["codebook"])[live], rtol=1e-5)
    np.testing.assert_allclose(got["cluster_size"], np.asarray(want["cluster_size"]), rtol=1e-6)
    rows = np.asarray(z.reshape(N, D))
    for code in got["codebook"][~live]:  # each reset code is one of this batch's encoder outputs
        assert np.abs(rows - code).max(axis=1).min() < 1e-6


def test_straight_through_gradient_is_identity(state):
    _, _, _, x, _ = state
    vq = VectorQuantizer(K, D)
    z = jnp.asarray(x, jnp.float32).reshape(2, N // 2, D)
    variables = vq.init(jax.random.key(0), z)
    g = jnp.asarray(np.random.default_rng(1).standard_normal(z.shape), jnp.float32)
    grad = jax.grad(lambda zz: jnp.sum(vq.apply(variables, zz)[0] * g))(z)
    np.testing.assert_allclose(np.asarray(grad), np.asarray(g), rtol=1e-6)
    zq, codes, _ = vq.apply(variables, z)
    np.testing.assert_allclose(np.asarray(zq), np.asarray(variables["codebook"]["codebook"])[np.asarray(codes)],
                               rtol=1e-5, atol=1e-6)


def test_commitment_gradient_pulls_encoder_output_towards_code(state):
    _, _, _, x, _ = state
    vq = VectorQuantizer(K, D)
    z = jnp.asarray(x, jnp.float32).reshape(2, N // 2, D)
    variables = vq.init(jax.random.key(0), z)
    zq, _, aux = vq.apply(variables, z)
    np.testing.assert_allclose(float(aux["commit_loss"]), float(jnp.mean((z - zq) ** 2)), rtol=1e-5)
    grad = jax.grad(lambda zz: vq.apply(variables, zz)[2]["commit_loss"])(z)
    np.testing.assert_allclose(np.asarray(grad), np.asarray(2 * (z - zq) / z.size), rtol=1e-4, atol=1e-8)


def test_perplexity_and_usage_match_numpy():
    assign = jnp.array([0, 0, 1, 2, 2, 2, 5, 5])
    w = jnp.ones((8,)).at[7].set(0.0)
    stats = code_statistics(assign, w, 8)
    p = np.array([2, 1, 3, 0, 0, 1, 0, 0], float) / 7
    p = p[p > 0]
    np.testing.assert_allclose(float(stats["perplexity"]), np.exp(-(p * np.log(p)).sum()), rtol=1e-5)
    assert float(stats["usage"]) == pytest.approx(4 / 8)
