"""The motion–text evaluator: unit embeddings, masking, InfoNCE against numpy, training."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax

from scemos_jax.models.evaluator import MotionEvaluator
from scemos_jax.models.losses import evaluator_loss
from models_fixtures import numpy_variables

B, T, LT, DT = 4, 24, 5, 16
TINY = dict(width=32, num_layers=1, num_heads=4, embed_dim=16, dropout=0.0)


def make_batch():
    # numpy draws: an eager jax.random draw compiles once per shape (about a second each on a CPU)
    rng = np.random.default_rng(0)
    motion = jnp.asarray(rng.standard_normal((B, T, 263)), jnp.float32)
    return {"motion": motion, "mask": jnp.ones((B, T), bool).at[0, 16:].set(False),
            "text": jnp.asarray(rng.standard_normal((B, LT, DT)), jnp.float32), "text_mask": jnp.ones((B, LT), bool).at[1, 3:].set(False)}


def test_embeddings_are_unit_and_ignore_padding():
    model = MotionEvaluator(**TINY)
    batch = make_batch()
    variables = jax.jit(model.init)(jax.random.key(1, impl="unsafe_rbg"), batch["motion"], batch["mask"], batch["text"], batch["text_mask"])
    apply = jax.jit(model.apply)
    m, t, scale = apply(variables, batch["motion"], batch["mask"], batch["text"], batch["text_mask"])
    assert m.shape == (B, 16) and t.shape == (B, 16)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(m), axis=-1), 1.0, rtol=1e-5)
    np.testing.assert_allclose(float(scale), 1 / 0.07, rtol=1e-5)
    m2, t2, _ = apply(variables, batch["motion"].at[0, 16:].set(9.0), batch["mask"],
                      batch["text"].at[1, 3:].set(9.0), batch["text_mask"])
    np.testing.assert_allclose(np.asarray(m2), np.asarray(m), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(t2), np.asarray(t), rtol=1e-5, atol=1e-6)


def test_info_nce_matches_numpy_and_falls():
    model = MotionEvaluator(**TINY)
    batch = make_batch()
    variables = numpy_variables(model, batch["motion"], batch["mask"], batch["text"], batch["text_mask"])
    loss_fn = jax.jit(functools.partial(evaluator_loss, model, train=False))
    loss, _ = loss_fn(variables, batch, jax.random.key(0))
    m, t, s = jax.jit(model.apply)(variables, batch["motion"], batch["mask"], batch["text"], batch["text_mask"])
    logits = float(s) * np.asarray(m, np.float64) @ np.asarray(t, np.float64).T

    def ce(lg):
        lse = np.log(np.exp(lg - lg.max(1, keepdims=True)).sum(1)) + lg.max(1)
        return (lse - np.diag(lg)).mean()

    np.testing.assert_allclose(float(loss), 0.5 * (ce(logits) + ce(logits.T)), rtol=1e-5)
    opt = optax.adam(3e-3)

    @jax.jit
    def step(params, opt_state, rng):
        (l, mt), g = jax.value_and_grad(lambda p: evaluator_loss(model, {"params": p}, batch, rng, True),
                                        has_aux=True)(params)
        updates, opt_state = opt.update(g, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, mt

    params, opt_state = variables["params"], opt.init(variables["params"])
    losses = []
    for i in range(30):
        params, opt_state, mt = step(params, opt_state, jax.random.key(i))
        losses.append(float(mt["loss"]))
    assert losses[-1] < 0.5 * losses[0], losses
