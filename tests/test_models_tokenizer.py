"""The conditional VQ-VAE: shapes, decoder causality, token-by-token decoding, training, paper size."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from scemos_jax.errors import ScemosError
from scemos_jax.models.losses import tokenizer_loss
from scemos_jax.models.tokenizer import MotionVQVAE
from models_fixtures import numpy_variables

B, T, N, G = 2, 80, 20, 16
TINY = dict(width=32, code_dim=16, codebook_size=64, depth=2, scene_grid=G, scene_voxel_widths=(4,), scene_cell_dim=16,
            scene_cell_patch=2)


# Test inputs come from numpy: an eager jax.random draw compiles per shape, 0.6 s for the motion
# and 6 s for a (2, 20, 16, 16, 16) voxel batch on a CPU.
def scene_for(repr_, seed, batch=B):
    if repr_ == "none":
        return None
    shape = (batch, N) + (G,) * (2 if repr_ == "heightmap" else 3)
    return jnp.asarray(np.random.default_rng(seed).uniform(size=shape), jnp.float32)


def random_codes(seed, shape):
    return jnp.asarray(np.random.default_rng(seed).integers(0, 64, shape), jnp.int32)


@pytest.fixture(scope="module")
def motion():
    return jnp.asarray(np.random.default_rng(0).standard_normal((B, T, 263)), jnp.float32)


@functools.lru_cache(maxsize=None)
def built(repr_="heightmap", fusion="concat", causal=True):
    model = MotionVQVAE(**TINY, scene_repr=repr_, scene_fusion=fusion, causal=causal)
    x = jnp.zeros((B, T, 263))
    variables = numpy_variables(model, x, scene_for(repr_, 2))
    decode = jax.jit(lambda v, c, s: model.apply(v, c, s, method=MotionVQVAE.decode))
    return model, variables, decode


@pytest.mark.parametrize("repr_,fusion", [("heightmap", "concat"), ("heightmap", "film"),
                                          ("heightmap", "cross_attention"), ("voxel", "concat"),
                                          ("voxel", "cross_attention"), ("none", "concat")])
def test_shapes_dtypes_and_codes(motion, repr_, fusion):
    model, variables, decode = built(repr_, fusion)
    scene = scene_for(repr_, 3)

    @jax.jit
    def run(v, x, s):  # one compilation for the forward and encode
        recon, aux = model.apply(v, x, s)
        codes, zq = model.apply(v, x, method=MotionVQVAE.encode)
        return recon, aux, codes, zq

    recon, aux, codes, zq = run(variables, motion, scene)
    # The cached jitted decode: the height-map models share its compilation with the causality tests.
    from_codes = decode(variables, codes, scene)
    assert recon.shape == (B, T, 263) and recon.dtype == jnp.float32
    assert aux["codes"].shape == (B, N) and aux["codes"].dtype == jnp.int32
    assert np.isfinite(np.asarray(recon)).all()
    np.testing.assert_array_equal(np.asarray(codes), np.asarray(aux["codes"]))
    assert zq.shape == (B, N, 16)
    np.testing.assert_allclose(np.asarray(from_codes), np.asarray(recon), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("fusion", ["concat", "film", "cross_attention"])
def test_decoder_is_causal_per_token(fusion):
    model, variables, decode = built("heightmap", fusion)
    codes = random_codes(41, (B, N))
    maps = scene_for("heightmap", 42)
    base = np.asarray(decode(variables, codes, maps))
    t = 7  # change the codes and maps of tokens > t: frames of tokens <= t must not move
    codes2 = codes.at[:, t + 1:].set(random_codes(43, (B, N - t - 1)))
    maps2 = maps.at[:, t + 1:].add(1.0)
    out = np.asarray(decode(variables, codes2, maps2))
    np.testing.assert_allclose(out[:, : 4 * (t + 1)], base[:, : 4 * (t + 1)], rtol=1e-5, atol=1e-5)
    assert np.abs(out[:, 4 * (t + 1):] - base[:, 4 * (t + 1):]).max() > 1e-3


def test_noncausal_ablation_sees_the_future():
    model, variables, decode = built("heightmap", "concat", causal=False)
    codes = random_codes(5, (B, N))
    maps = scene_for("heightmap", 6)
    base = np.asarray(decode(variables, codes, maps))
    out = np.asarray(decode(variables, codes, maps.at[:, 8:].add(1.0)))
    assert np.abs(out[:, 28:32] - base[:, 28:32]).max() > 1e-4


def test_token_by_token_decoding_equals_window_decoding():
    model, variables, decode = built("heightmap", "concat")
    codes = random_codes(71, (B, N))
    maps = scene_for("heightmap", 72)
    window = np.asarray(decode(variables, codes, maps))
    step = jax.jit(lambda c, s, t: model.apply(variables, c, s, t, method=MotionVQVAE.decode_token))
    junk_codes = random_codes(73, (B, N))
    frames = []
    for t in range(N):
        # Only tokens <= t are known during generation; later entries hold junk.
        known = jnp.arange(N)[None, :] <= t
        c = jnp.where(known, codes, junk_codes)
        s = jnp.where(known[..., None, None], maps, -maps)
        frames.append(np.asarray(step(c, s, t)))
    np.testing.assert_allclose(np.concatenate(frames, axis=1), window, rtol=1e-5, atol=1e-5)


def test_model_init_gives_the_documented_collections(motion):
    model = MotionVQVAE(**TINY)
    variables = jax.jit(model.init)(jax.random.key(1, impl="unsafe_rbg"), motion, scene_for("heightmap", 2))
    assert set(variables) == {"params", "codebook"}
    cb = variables["codebook"]["quantizer"]
    assert cb["codebook"].shape == (64, 16) and cb["embed_sum"].shape == (64, 16)
    # Counts start at 0: every code the first training batch leaves unused is seeded from it.
    np.testing.assert_array_equal(np.asarray(cb["cluster_size"]), np.zeros(64))
    np.testing.assert_array_equal(np.asarray(cb["embed_sum"]), np.zeros((64, 16)))
    assert set(variables["params"]) >= {"encoder", "decoder"}


def test_bad_inputs_raise_clear_errors(motion):
    model, variables, _ = built("heightmap", "concat")
    with pytest.raises(ScemosError, match="scene shape"):
        model.apply(variables, motion, jnp.zeros((B, N, 32, 32)))
    with pytest.raises(ScemosError, match="multiple of 4"):
        model.apply(variables, motion[:, :78], jnp.zeros((B, N, G, G)))
    with pytest.raises(ScemosError, match="scene.grid"):
        MotionVQVAE(scene_grid=24).init(jax.random.key(0), motion, jnp.zeros((B, N, 24, 24)))


def test_tokenizer_loss_falls_with_adam(motion):
    model, variables, _ = built("heightmap", "concat")
    batch = {"motion": motion, "heightmap": scene_for("heightmap", 8),
             "mask": jnp.ones((B, T)).at[1, 60:].set(0.0)}
    opt = optax.adam(3e-3)

    @jax.jit
    def step(params, codebook, opt_state, rng):
        def f(p):
            return tokenizer_loss(model, {"params": p, "codebook": codebook}, batch, rng, True)
        (loss, (metrics, codebook)), grads = jax.value_and_grad(f, has_aux=True)(params)
        updates, opt_state = opt.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), codebook, opt_state, metrics

    params, codebook = variables["params"], variables["codebook"]
    opt_state = opt.init(params)
    losses = []
    for i in range(30):
        params, codebook, opt_state, m = step(params, codebook, opt_state, jax.random.key(i))
        losses.append(float(m["loss"]))
    assert np.isfinite(losses).all()
    assert losses[-1] < 0.7 * losses[0], losses
    assert not np.allclose(np.asarray(codebook["quantizer"]["codebook"]),
                           np.asarray(variables["codebook"]["quantizer"]["codebook"]))
    loss_eval, (m_eval, cb_eval) = jax.jit(tokenizer_loss, static_argnums=(0, 4))(model, {"params": params, "codebook": codebook}, batch,
                                              jax.random.key(0), False)
    jax.tree.map(np.testing.assert_array_equal, cb_eval, codebook)  # evaluation leaves the codebook alone
    assert np.isfinite(float(loss_eval))
    assert {"rec", "vel", "commit", "perplexity", "usage", "rec_root_yaw_vel"} <= set(m_eval)


def test_paper_sized_tokenizer_builds_and_runs_at_batch_2(motion):
    model = MotionVQVAE()  # width 512, K 1024, D 512, grid 32, concat, causal decoder
    maps = jnp.zeros((B, N, 32, 32))
    variables = numpy_variables(model, motion, maps)
    n_params = sum(p.size for p in jax.tree.leaves(variables["params"]))
    print(f"paper VQ-VAE parameters: {n_params:,}")
    assert variables["codebook"]["quantizer"]["codebook"].shape == (1024, 512)
    recon, aux = jax.jit(model.apply)(variables, motion, maps)
    assert recon.shape == (B, T, 263) and np.isfinite(np.asarray(recon)).all()
    assert 15e6 < n_params < 40e6
