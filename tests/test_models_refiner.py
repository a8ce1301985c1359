"""The trajectory refiner: root-invariant inputs (numpy reference, blindness to the root), training."""

import jax
import jax.numpy as jnp
import numpy as np
import optax

from scemos_jax.models.losses import refiner_loss
from scemos_jax.models.refiner import TrajectoryRefiner, root_invariant_features
from scemos_jax.motion import layout
from models_fixtures import numpy_variables

B, T = 2, 40


def test_root_invariant_features_match_numpy():
    x = np.random.default_rng(0).normal(size=(B, T, 263))
    got = np.asarray(root_invariant_features(jnp.asarray(x)))
    vel = x[..., 193:259].reshape(B, T, 22, 3)
    want = np.concatenate([x[..., 4:67], x[..., 67:193], (vel[:, :, 1:] - vel[:, :, :1]).reshape(B, T, 63),
                           x[..., 259:263]], axis=-1)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
    assert got.shape == (B, T, 256)
    assert root_invariant_features(jnp.asarray(x), use_root_height=True).shape == (B, T, 257)


def test_refiner_is_blind_to_the_trajectory_channels():
    model = TrajectoryRefiner(width=32, num_stacks=1, depth=2)
    # numpy draws: an eager jax.random draw compiles once per shape (about a second each on a CPU)
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.standard_normal((B, T, 263)), jnp.float32)
    variables = numpy_variables(model, x)
    apply = jax.jit(model.apply)
    base = np.asarray(apply(variables, x))
    assert base.shape == (B, T, 3)
    # A different trajectory: new root channels (yaw vel, planar vel, height) and the same extra
    # velocity added to every joint (the root moves, the body does not).
    shift = jnp.asarray(rng.standard_normal((B, T, 1, 3)), jnp.float32)
    vel = x[..., 193:259].reshape(B, T, 22, 3) + shift
    moved = x.at[..., 0:4].set(jnp.asarray(rng.standard_normal((B, T, 4)), jnp.float32)).at[..., 193:259].set(vel.reshape(B, T, 66))
    np.testing.assert_allclose(np.asarray(apply(variables, moved)), base, rtol=1e-4, atol=1e-4)
    # ... while the body's own motion does matter.
    assert np.abs(np.asarray(apply(variables, x.at[..., 4:67].add(0.5))) - base).max() > 1e-3
    assert np.abs(np.asarray(apply(variables, x.at[..., 200:203].add(0.5))) - base).max() > 1e-3


def test_refiner_loss_falls_with_adam():
    model = TrajectoryRefiner(width=32, num_stacks=1, depth=2)
    motion = jnp.asarray(np.random.default_rng(2).standard_normal((B, T, 263)), jnp.float32)
    # A learnable target: a fixed smooth function of the visible features.
    traj = jnp.tanh(motion[..., 4:7] + 0.5 * motion[..., 259:262])
    batch = {"motion": motion, "trajectory": traj, "mask": jnp.ones((B, T)).at[0, 30:].set(0.0)}
    variables = numpy_variables(model, motion)
    opt = optax.adam(3e-3)

    @jax.jit
    def step(params, opt_state):
        (loss, m), g = jax.value_and_grad(lambda p: refiner_loss(model, {"params": p}, batch, None, True),
                                          has_aux=True)(params)
        updates, opt_state = opt.update(g, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, m

    params, opt_state = variables["params"], opt.init(variables["params"])
    losses = []
    for _ in range(30):
        params, opt_state, m = step(params, opt_state)
        losses.append(float(m["loss"]))
    assert losses[-1] < 0.6 * losses[0], losses
    pred = np.asarray(model.apply({"params": params}, motion), np.float64)
    t = np.asarray(traj, np.float64)
    w = np.asarray(batch["mask"])
    l1 = (np.abs(pred - t).mean(-1) * w).sum() / w.sum()
    pair = w[:, 1:] * w[:, :-1]
    l1d = (np.abs(np.diff(pred, axis=1) - np.diff(t, axis=1)).mean(-1) * pair).sum() / pair.sum()
    loss, m = refiner_loss(model, {"params": params}, batch, None, False, lambda_r=1.0, lambda_v=0.5)
    np.testing.assert_allclose(float(loss), l1 + 0.5 * l1d, rtol=1e-4)


def test_layout_trajectory_is_what_the_refiner_predicts():
    assert [s.stop - s.start for s in layout.TRAJECTORY] == [1, 2]
