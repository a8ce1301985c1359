"""The planner: shapes, causality, KV-cache decoding, guidance, condition drops, BEV CNN, paper size."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from scemos_jax.models.bev_cnn import BevCNN, adaptive_avg_pool
from scemos_jax.errors import ScemosError
from scemos_jax.models.losses import planner_loss
from scemos_jax.models.planner import MotionPlanner, decode_step, guided_logits, init_cache, special_ids
from models_fixtures import numpy_variables

B, L, LT, DT, DB, K = 2, 12, 6, 24, 20, 32
TINY = dict(codebook_size=K, width=32, num_layers=2, num_heads=4, max_len=16, dropout=0.0)


@pytest.fixture(scope="module")
def inputs():
    # numpy draws: an eager jax.random draw compiles once per shape (about a second each on a CPU)
    rng = np.random.default_rng(0)
    tokens = jnp.asarray(rng.integers(0, K + 3, (B, L)), jnp.int32)
    text = jnp.asarray(rng.standard_normal((B, LT, DT)), jnp.float32)
    text_mask = jnp.array([[1, 1, 1, 0, 0, 0], [1, 1, 1, 1, 1, 1]], bool)
    bev = jnp.asarray(rng.standard_normal((B, 49, DB)), jnp.float32)
    return tokens, text, text_mask, bev


@functools.lru_cache(maxsize=None)
def built(bev_encoder="features", predict_goal=False):
    model = MotionPlanner(**TINY, bev_encoder=bev_encoder, predict_goal=predict_goal)
    tokens = jnp.zeros((B, L), jnp.int32)
    bev = jnp.zeros((B, 49, DB)) if bev_encoder == "features" else jnp.zeros((B, 64, 64, 3), jnp.uint8)
    variables = numpy_variables(model, tokens, jnp.zeros((B, LT, DT)), jnp.ones((B, LT), bool), bev)
    return model, variables, jax.jit(model.apply)


def test_special_ids_are_after_the_codes():
    assert special_ids(1024) == {"end": 1024, "pad": 1025, "bos": 1026}


def test_init_and_logit_shapes(inputs):
    model = MotionPlanner(**TINY)
    variables = jax.jit(model.init)(jax.random.key(0, impl="unsafe_rbg"), *inputs)
    assert set(variables) == {"params"}
    logits = jax.jit(model.apply)(variables, *inputs)
    assert logits.shape == (B, L, K + 1) and logits.dtype == jnp.float32
    assert np.isfinite(np.asarray(logits)).all()


def test_outputs_at_i_ignore_inputs_after_i(inputs):
    model, variables, apply = built()
    tokens, text, text_mask, bev = inputs
    base = np.asarray(apply(variables, *inputs))
    i = 5
    changed = tokens.at[:, i + 1:].set((tokens[:, i + 1:] + 7) % (K + 3))
    out = np.asarray(apply(variables, changed, text, text_mask, bev))
    np.testing.assert_allclose(out[:, : i + 1], base[:, : i + 1], rtol=1e-5, atol=1e-5)
    assert np.abs(out[:, i + 1:] - base[:, i + 1:]).max() > 1e-4


def test_padded_text_entries_are_ignored(inputs):
    model, variables, apply = built()
    tokens, text, text_mask, bev = inputs
    base = np.asarray(apply(variables, *inputs))
    out = np.asarray(apply(variables, tokens, text.at[0, 3:].set(100.0), text_mask, bev))
    np.testing.assert_allclose(out, base, rtol=1e-5, atol=1e-5)


def decode_token_by_token(model, params, tokens, text, text_mask, bev, drop_t, drop_b, *goal):
    """Logits (B, L, V) of feeding `tokens` one at a time through the KV cache, and the final cache."""
    cache = jax.jit(functools.partial(init_cache, model))(params, text, text_mask, bev, drop_t, drop_b, *goal)
    step = jax.jit(functools.partial(decode_step, model))
    steps = []
    for i in range(tokens.shape[1]):
        logits, cache = step(params, tokens[:, i], cache)
        steps.append(np.asarray(logits))
    return np.stack(steps, axis=1), cache

def test_kv_cache_decoding_equals_full_forward(inputs):
    model, variables, apply = built()
    tokens, text, text_mask, bev = inputs
    drop_t, drop_b = jnp.array([False, True]), jnp.array([True, False])
    full = np.asarray(apply(variables, tokens, text, text_mask, bev, drop_t, drop_b))
    steps, cache = decode_token_by_token(model, variables["params"], tokens, text, text_mask, bev, drop_t, drop_b)
    np.testing.assert_allclose(steps, full, rtol=1e-4, atol=1e-4)
    assert int(cache["cursor"]["index"]) == L


def test_dropped_conditions_use_null_embeddings(inputs):
    model, variables, apply = built()
    tokens, text, text_mask, bev = inputs
    both = jnp.ones((B,), bool)
    a = np.asarray(apply(variables, tokens, text, text_mask, bev, both, both))
    b = np.asarray(apply(variables, tokens, -text, jnp.ones_like(text_mask), 3.0 * bev, both, both))
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)  # the unconditional branch sees no condition
    cond = np.asarray(apply(variables, *inputs))
    assert np.abs(cond - a).max() > 1e-4
    # Dropping only sample 0's text leaves sample 1 untouched.
    one = np.asarray(apply(variables, tokens, text, text_mask, bev, jnp.array([True, False]), None))
    np.testing.assert_allclose(one[1], cond[1], rtol=1e-5, atol=1e-5)
    assert np.abs(one[0] - cond[0]).max() > 1e-4


def test_guided_logits_formula():
    cond = np.array([[1.0, -2.0, 0.5]])
    uncond = np.array([[0.5, 1.0, 0.0]])
    for s in (0.0, 1.0, 2.5):
        np.testing.assert_allclose(np.asarray(guided_logits(jnp.asarray(cond), jnp.asarray(uncond), s)),
                                   uncond + s * (cond - uncond), rtol=1e-6)


def test_planner_loss_falls_and_masks_padding(inputs):
    model, variables, _ = built()
    tokens, text, text_mask, bev = inputs
    targets = jnp.concatenate([tokens[:, 1:] % K, jnp.full((B, 1), K)], axis=1)
    loss_mask = jnp.ones((B, L)).at[1, 9:].set(0.0)
    batch = {"tokens": tokens, "targets": targets.at[1, 9:].set(K + 1), "loss_mask": loss_mask,
             "text": text, "text_mask": text_mask, "bev": bev}
    opt = optax.adam(3e-3)

    @jax.jit
    def step(params, opt_state, rng):
        (loss, m), g = jax.value_and_grad(lambda p: planner_loss(model, {"params": p}, batch, rng, True),
                                          has_aux=True)(params)
        updates, opt_state = opt.update(g, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, m

    params = variables["params"]
    opt_state = opt.init(params)
    losses = []
    for i in range(30):
        params, opt_state, m = step(params, opt_state, jax.random.key(i))
        losses.append(float(m["loss"]))
    assert np.isfinite(losses).all() and losses[-1] < 0.5 * losses[0], losses
    assert float(m["tokens"]) == B * L - 3 and 0.0 <= float(m["accuracy"]) <= 1.0


def test_cross_entropy_matches_numpy(inputs):
    model, variables, apply = built()
    tokens, text, text_mask, bev = inputs
    targets = (tokens + 1) % (K + 1)
    mask = jnp.ones((B, L)).at[0, :4].set(0.0)
    batch = {"tokens": tokens, "targets": targets, "loss_mask": mask, "text": text, "text_mask": text_mask, "bev": bev}
    loss, m = jax.jit(functools.partial(planner_loss, model, train=False))(variables, batch, jax.random.key(0))
    logits = np.asarray(apply(variables, *inputs), np.float64)
    logp = logits - np.log(np.exp(logits - logits.max(-1, keepdims=True)).sum(-1, keepdims=True)) - logits.max(-1, keepdims=True)
    nll = -np.take_along_axis(logp, np.asarray(targets)[..., None], -1)[..., 0]
    want = (nll * np.asarray(mask)).sum() / np.asarray(mask).sum()
    np.testing.assert_allclose(float(loss), want, rtol=1e-5)


def test_bev_cnn_path_and_adaptive_pooling():
    model, variables, apply = built("cnn")
    images = jnp.asarray(np.random.default_rng(1).integers(0, 256, (B, 64, 64, 3)), jnp.uint8)
    logits = apply(variables, jnp.zeros((B, L), jnp.int32), jnp.zeros((B, LT, DT)), jnp.ones((B, LT), bool), images)
    assert logits.shape == (B, L, K + 1) and np.isfinite(np.asarray(logits)).all()
    x = np.random.default_rng(0).normal(size=(1, 10, 10, 2))
    pooled = np.asarray(adaptive_avg_pool(jnp.asarray(x), 7))
    # torch's adaptive bins for 10 -> 7: start floor(i*10/7), end ceil((i+1)*10/7)
    i, j = 3, 5
    r0, r1, c0, c1 = 4, 6, 7, 9
    np.testing.assert_allclose(pooled[0, i, j], x[0, r0:r1, c0:c1].mean(axis=(0, 1)), rtol=1e-5)


def test_bad_inputs_raise(inputs):
    model, variables, apply = built()
    tokens, text, text_mask, bev = inputs
    with pytest.raises(ScemosError, match="BEV"):
        model.apply(variables, tokens, text, text_mask, bev[:, :30])
    with pytest.raises(ScemosError, match="max_len"):
        model.apply(variables, jnp.zeros((B, 40), jnp.int32), text, text_mask, bev)


def test_paper_sized_planner_and_bev_cnn_run_at_batch_2():
    model = MotionPlanner(bev_encoder="cnn")  # 8 layers, 8 heads, width 512, K = 1024
    tokens = jnp.zeros((B, 24), jnp.int32)
    text = jnp.zeros((B, 16, 1024))
    images = jnp.zeros((B, 224, 224, 3), jnp.uint8)
    variables = numpy_variables(model, tokens, text, jnp.ones((B, 16), bool), images)
    n_all = sum(p.size for p in jax.tree.leaves(variables["params"]))
    n_cnn = sum(p.size for p in jax.tree.leaves(variables["params"]["bev_cnn"]))
    print(f"paper planner parameters: {n_all - n_cnn:,} + BEV CNN {n_cnn:,}")
    logits = jax.jit(model.apply)(variables, tokens, text, jnp.ones((B, 16), bool), images)
    assert logits.shape == (B, 24, 1025) and np.isfinite(np.asarray(logits)).all()
    assert 20e6 < n_all - n_cnn < 40e6 and 1e6 < n_cnn < 6e6


def test_goal_head_loss_is_finite_and_falls(inputs):
    model, variables, _ = built(predict_goal=True)
    tokens, text, text_mask, bev = inputs
    batch = {"tokens": tokens, "targets": tokens % K, "loss_mask": jnp.ones((B, L)), "text": text,
             "text_mask": text_mask, "bev": bev, "goal": jnp.array([[0.5, 3.0, 6.0], [-1.5, 1.0, 2.0]])}
    loss = functools.partial(planner_loss, model, p_drop_text=0.0, p_drop_bev=0.0, goal_weight=1.0)
    opt = optax.adam(3e-3)

    @jax.jit
    def step(params, opt_state, rng):
        (_, m), g = jax.value_and_grad(lambda p: loss({"params": p}, batch, rng, True), has_aux=True)(params)
        updates, opt_state = opt.update(g, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, m

    params, history = variables["params"], []
    opt_state = opt.init(params)
    for i in range(30):
        params, opt_state, m = step(params, opt_state, jax.random.key(i))
        history.append(float(m["goal_loss"]))
    assert np.isfinite(history).all() and history[-1] < 0.2 * history[0], history
    assert float(m["loss"]) > float(m["ce"])  # the goal term is part of the loss
    # chance = the batch mean goal (-0.5, 2.0): each row is √2 m from it
    np.testing.assert_allclose(float(m["goal_chance_m"]), np.hypot(1.0, 1.0), rtol=1e-5)
    assert float(m["goal_err_m"]) < float(m["goal_chance_m"])


def test_goal_loss_needs_the_goal_key_and_head(inputs):
    model, variables, apply = built(predict_goal=True)
    tokens, text, text_mask, bev = inputs
    batch = {"tokens": tokens, "targets": tokens % K, "loss_mask": jnp.ones((B, L)), "text": text,
             "text_mask": text_mask, "bev": bev}
    with pytest.raises(ScemosError, match="goal"):
        planner_loss(model, variables, batch, jax.random.key(0), False, goal_weight=0.5)
    plain, plain_vars, plain_apply = built()
    with pytest.raises(ScemosError, match="predict_goal"):
        planner_loss(plain, plain_vars, {**batch, "goal": jnp.zeros((B, 3))}, jax.random.key(0), False, goal_weight=0.5)
    # its parameters exist only when the planner is built with it (older checkpoints still restore)
    assert "goal_head" in variables["params"] and "goal_head" not in plain_vars["params"]


def test_joint_drops_train_the_branch_guidance_subtracts():
    from scemos_jax.models.losses import draw_condition_drops

    drop_t, drop_b = (np.asarray(d) for d in draw_condition_drops(jax.random.key(0), 4000, 0.0, 0.0, 0.3))
    assert (drop_t == drop_b).all() and 0.27 < drop_t.mean() < 0.33
    drop_t, drop_b = (np.asarray(d) for d in draw_condition_drops(jax.random.key(1), 4000, 0.1, 0.1, 0.1))
    both = (drop_t & drop_b).mean()
    assert 0.08 < both < 0.13  # 0.1 + 0.9·0.01, against 0.01 for independent drops alone


def test_goal_input_is_a_prefix_token_and_cached_decoding_still_matches(inputs):
    tokens, text, text_mask, bev = inputs
    model = MotionPlanner(**TINY, goal_input=True)
    goal = jnp.array([[0.5, 3.0], [-1.5, 1.0]])
    variables = numpy_variables(model, tokens, text, text_mask, bev, goal_xz=goal)
    apply = jax.jit(model.apply)
    drop_t, drop_b = jnp.array([False, True]), jnp.array([False, False])
    full = np.asarray(apply(variables, tokens, text, text_mask, bev, drop_t, drop_b, goal_xz=goal))
    steps, _ = decode_token_by_token(model, variables["params"], tokens, text, text_mask, bev, drop_t, drop_b, goal)
    np.testing.assert_allclose(steps, full, rtol=1e-4, atol=1e-4)
    moved = np.asarray(apply(variables, tokens, text, text_mask, bev, drop_t, drop_b, goal_xz=goal + 2.0))
    assert np.abs(moved - full).max() > 1e-4  # the goal conditions the plan
    # dropped with the BEV (the unconditional branch): the goal no longer matters
    both = jnp.ones((B,), bool)
    a = np.asarray(apply(variables, tokens, text, text_mask, bev, both, both, goal_xz=goal))
    b = np.asarray(apply(variables, tokens, text, text_mask, bev, both, both, goal_xz=goal + 2.0))
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)
    with pytest.raises(ScemosError, match="goal_input"):
        model.apply(variables, tokens, text, text_mask, bev)


def test_goal_augment_turns_only_the_goal_heads_view_and_only_in_training(inputs):
    model, variables, _ = built("cnn", predict_goal=True)
    tokens, text, text_mask, _ = inputs
    images = jnp.asarray(np.random.default_rng(2).integers(0, 256, (B, 64, 64, 3)), jnp.uint8)
    batch = {"tokens": tokens, "targets": tokens % K, "loss_mask": jnp.ones((B, L)), "text": text,
             "text_mask": text_mask, "bev_image": images, "goal": jnp.array([[0.5, 3.0, 6.0], [-1.5, 1.0, 2.0]])}
    key = jax.random.key(3)

    def plain(train, goal_augment="none"):  # one compile per case beats eager dispatch of the CNN here
        loss = functools.partial(planner_loss, model, goal_weight=1.0, goal_augment=goal_augment)
        return jax.jit(loss, static_argnums=(3,))(variables, batch, key, train)

    (_, m0), (_, e0) = plain(True), plain(False)
    for kind in ("mirror", "square"):
        _, m1 = plain(True, goal_augment=kind)
        np.testing.assert_allclose(float(m1["ce"]), float(m0["ce"]), rtol=1e-6)  # the plan's rows untouched
        assert float(m1["goal_loss"]) != float(m0["goal_loss"]), kind
    _, e1 = plain(False, goal_augment="square")  # evaluation reads the views as they are
    np.testing.assert_allclose(float(e1["goal_loss"]), float(e0["goal_loss"]), rtol=1e-6)
    with pytest.raises(ScemosError, match="goal_augment must be one of"):
        planner_loss(model, variables, batch, key, True, goal_weight=1.0, goal_augment="rotate")
    feat_model, feat_vars, _ = built(predict_goal=True)
    with pytest.raises(ScemosError, match="goal_augment"):
        planner_loss(feat_model, feat_vars, {**batch, "bev": inputs[3]}, key, True, goal_weight=1.0, goal_augment="square")
