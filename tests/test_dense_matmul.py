"""models/matmul.py: the dense matmul with a library-friendly kernel gradient computes the same values
and gradients as lax.dot_general (float64 numpy reference), and the transformer block that uses it
has the same parameters, outputs and gradients as with plain lax.dot_general."""

import re

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import scemos_jax.models.attention as attention
from scemos_jax.models.matmul import dense_dot_general, dense_matmul


@pytest.mark.parametrize("k, n", [(6, 10), (10, 6)])  # both branches: x narrower than g, and wider
def test_dense_matmul_matches_float64_reference(k, n):
    rng = np.random.default_rng(0)
    x, w, g = (rng.standard_normal(s) for s in ((3, 5, k), (k, n), (3, 5, n)))
    y, vjp = jax.vjp(dense_matmul, jnp.asarray(x, jnp.float32), jnp.asarray(w, jnp.float32))
    dx, dw = vjp(jnp.asarray(g, jnp.float32))
    np.testing.assert_allclose(y, x @ w, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(dx, g @ w.T, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(dw, x.reshape(-1, k).T @ g.reshape(-1, n), rtol=1e-5, atol=1e-5)
    assert dx.dtype == dw.dtype == jnp.float32


def test_other_contractions_fall_back_to_dot_general():
    a, b = jnp.ones((4, 3)), jnp.arange(12.0).reshape(4, 3)
    dims = (((0,), (0,)), ((), ()))
    np.testing.assert_array_equal(dense_dot_general(a, b, dims), jax.lax.dot_general(a, b, dims))


def _block_outputs(monkeypatch, dot_general):
    monkeypatch.setattr(attention, "dense_dot_general", dot_general)
    block = attention.TransformerBlock(num_heads=2, mlp_ratio=4, dropout=0.0)
    x = jnp.asarray(np.random.default_rng(1).standard_normal((2, 7, 16)), jnp.float32)
    mask = jnp.tril(jnp.ones((7, 7), bool))[None, None]
    params = block.init(jax.random.PRNGKey(0), x, mask)["params"]
    loss = lambda p, x: jnp.sum(jnp.tanh(block.apply({"params": p}, x, mask)))
    value, grads = jax.jit(jax.value_and_grad(loss, argnums=(0, 1)))(params, x)
    return params, value, grads


def test_transformer_block_unchanged(monkeypatch):
    params_new, value_new, grads_new = _block_outputs(monkeypatch, dense_dot_general)
    params_old, value_old, grads_old = _block_outputs(monkeypatch, jax.lax.dot_general)
    assert jax.tree.structure(params_new) == jax.tree.structure(params_old)
    jax.tree.map(np.testing.assert_array_equal, params_new, params_old)
    np.testing.assert_allclose(value_new, value_old, rtol=1e-6)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6), grads_new, grads_old)


def test_kernel_gradient_reaches_xla_in_row_major_form():
    """The point of the module: in the compiled gradient of a dense layer, every 2-D dot contracts
    the last dimension of its left operand (the form XLA CPU's library kernels take)."""
    dense = nn.Dense(24, dot_general=dense_dot_general)
    x = jnp.ones((4, 9, 8))
    params = dense.init(jax.random.PRNGKey(0), x)["params"]
    grad = jax.jit(jax.grad(lambda p, x: jnp.sum(jnp.tanh(dense.apply({"params": p}, x)) ** 2), argnums=(0, 1)))
    hlo = grad.lower(params, x).compile().as_text()
    dots = re.findall(r"= f32\[\d+,\d+\]\{1,0\} dot\([^)]*\), lhs_contracting_dims=\{(\d)\}", hlo)
    assert dots and set(dots) == {"1"}, dots
