"""The exact shortcuts of the generation loop: the streaming causal decoder equals decoding the
window, and the trimmed planner prefix (shorter text, shared unconditional rows, fewer positions)
gives the logits of the full forward pass; text batches pad to small buckets."""

from __future__ import annotations

import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import generate_workdir as gw  # noqa: E402

from scemos_jax.encoders.text import pad_bucket  # noqa: E402
from scemos_jax.errors import ScemosError  # noqa: E402
from scemos_jax.generate import planner_steps  # noqa: E402
from scemos_jax.bench._random_models import random_models, random_variables  # noqa: E402
from scemos_jax.generate.sampling import guided_logits  # noqa: E402
from scemos_jax.models.tokenizer import MotionVQVAE, decode_stream  # noqa: E402

N_TOKENS = 12  # more than the decoder's receptive field needs to show carried state matters
GRID = 16

VARIANTS = [("heightmap", "concat", "layer"), ("heightmap", "film", "group"),
            ("heightmap", "cross_attention", "layer"), ("none", "concat", "none")]


def _tokenizer(repr_, fusion, norm):
    model = MotionVQVAE(width=32, code_dim=16, codebook_size=64, depth=2, norm=norm, scene_repr=repr_,
                        scene_fusion=fusion, scene_grid=GRID, scene_cell_dim=16)
    x = jnp.zeros((1, 4 * N_TOKENS, model.input_dim))
    scene = None if repr_ == "none" else jnp.zeros((1, N_TOKENS, GRID, GRID))
    abstract = jax.eval_shape(lambda: model.init(jax.random.PRNGKey(0), x, scene))
    return model, random_variables(abstract, seed=3)


@pytest.mark.parametrize("repr_,fusion,norm", VARIANTS)
def test_streaming_decoder_equals_window_decoding(repr_, fusion, norm):
    model, variables = _tokenizer(repr_, fusion, norm)
    rng = np.random.default_rng(0)
    codes = jnp.asarray(rng.integers(0, 64, (2, N_TOKENS)), jnp.int32)
    maps = None if repr_ == "none" else jnp.asarray(rng.uniform(0, 0.6, (2, N_TOKENS, GRID, GRID)), jnp.float32)
    window = np.asarray(model.apply(variables, codes, maps, method=MotionVQVAE.decode))
    step = jax.jit(lambda c, s, st: decode_stream(model, variables, c, s, st))
    state, frames = None, []
    for t in range(0, N_TOKENS, 2):  # two tokens per call here, then one per call below
        out, state = step(codes[:, t:t + 2], None if maps is None else maps[:, t:t + 2], state)
        frames.append(np.asarray(out))
    np.testing.assert_allclose(np.concatenate(frames, axis=1), window, rtol=1e-5, atol=1e-5)
    state, last = None, None
    for t in range(N_TOKENS):
        last, state = step(codes[:, t:t + 1], None if maps is None else maps[:, t:t + 1], state)
    np.testing.assert_allclose(np.asarray(last), window[:, -4:], rtol=1e-5, atol=1e-5)
    # Without the carried state the last token is decoded as if it opened a window: not the same.
    alone, _ = step(codes[:, -1:], None if maps is None else maps[:, -1:], None)
    assert np.abs(np.asarray(alone) - window[:, -4:]).max() > 1e-3


def test_streaming_needs_a_causal_decoder():
    model = MotionVQVAE(width=32, code_dim=16, codebook_size=64, depth=1, causal=False, scene_repr="none",
                        scene_grid=GRID)
    x = jnp.zeros((1, 8, model.input_dim))
    variables = random_variables(jax.eval_shape(lambda: model.init(jax.random.PRNGKey(0), x)), seed=0)
    with pytest.raises(ScemosError, match="causal"):
        decode_stream(model, variables, jnp.zeros((1, 1), jnp.int32), None)


@pytest.fixture(scope="module")
def tiny():
    return random_models("tiny", text_encoder=gw.HashedTextEncoder())


def test_trimmed_prefix_with_shared_null_rows_gives_the_full_forward_logits(tiny):
    planner, params = tiny.planner, jax.device_put(tiny.planner_params)
    text, mask = tiny.text_encoder.encode(["walk to the sofa", "sit"], max_length=tiny.text_len)
    short, short_mask = planner_steps.trim_text(text, mask)
    assert short.shape[1] == 4 and short_mask.all(axis=0).sum() == 1  # 4 words -> 4 positions of 8
    rng = np.random.default_rng(1)
    images = jnp.asarray(rng.integers(0, 255, (2, tiny.bev_size, tiny.bev_size, 3)), jnp.uint8)
    length = 6
    gen, gen_params = planner_steps.generation_planner(planner, params, length)
    feats = planner_steps.bev_features(planner, params, images)
    state = planner_steps.join_branches(planner_steps.prefix_cache(gen, gen_params, short, short_mask, feats, False),
                                        planner_steps.null_cache(gen, gen_params, short, short_mask, feats))
    tokens = np.array([[tiny.codebook_size + 2, 5, 17, 3, 9]] * 2, np.int32)
    tokens[1, 1:] = [30, 2, 2, 11]  # codes < K (tiny K = 32)
    got = []
    for j in range(tokens.shape[1]):
        logits, state = planner_steps.cached_feed(gen, gen_params, state, jnp.asarray(tokens[:, j]), 3.0, True)
        got.append(np.asarray(logits))
    on, off = jnp.zeros((2,), bool), jnp.ones((2,), bool)
    cond = planner.apply({"params": params}, jnp.asarray(tokens), text, mask, images, on, on)
    uncond = planner.apply({"params": params}, jnp.asarray(tokens), text, mask, images, off, off)
    want = np.asarray(guided_logits(cond, uncond, 3.0))
    np.testing.assert_allclose(np.stack(got, axis=1), want, rtol=1e-4, atol=1e-4)


def test_text_batches_pad_to_small_buckets():
    assert [pad_bucket(n, 32) for n in (1, 2, 3, 5, 9, 17, 32)] == [1, 2, 4, 8, 16, 32, 32]
    assert pad_bucket(5, 6) == 6  # never beyond the encoder's batch size
