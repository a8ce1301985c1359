"""A dense layer's matmul whose kernel gradient runs in XLA CPU's fast dot kernels (docs/performance.md).

XLA's CPU backend hands a dot to its library kernels (YNNPACK) only when the left operand is
row-major with the contracted dimension last; otherwise the dot falls back to Eigen, slower at the
planner's shapes (half the speed with one thread, up to a third slower with two). The kernel
gradient of y = x·W is xᵀ·g, contracted over the batch rows, and after layout assignment XLA leaves
it in the slow form. `dense_dot_general` computes the same xᵀ·g from an explicitly transposed
operand, the narrower of x and g (an optimisation barrier keeps XLA from folding the transpose back
into the dot). Same values, same parameters; only the order of the float sums in the gradient may
differ. Elsewhere (GPU, TPU) the extra transpose is one copy per layer.
"""

from __future__ import annotations

from functools import partial

import jax


@partial(jax.custom_vjp, nondiff_argnums=(2,))
def dense_matmul(x: jax.Array, kernel: jax.Array, precision=None) -> jax.Array:
    """x (..., K) · kernel (K, N) -> (..., N)."""
    return jax.lax.dot_general(x, kernel, (((x.ndim - 1,), (0,)), ((), ())), precision=precision)


def _forward(x, kernel, precision):
    return dense_matmul(x, kernel, precision), (x, kernel)


def _backward(precision, residuals, g):
    x, kernel = residuals
    dx = jax.lax.dot_general(g, kernel, (((g.ndim - 1,), (1,)), ((), ())), precision=precision)
    x2, g2 = x.reshape(-1, x.shape[-1]), g.reshape(-1, g.shape[-1])
    nn_dot = lambda a, b: jax.lax.dot_general(a, b, (((1,), (0,)), ((), ())), precision=precision)
    barrier = jax.lax.optimization_barrier  # keeps each transpose a copy of its own
    if x2.shape[1] <= g2.shape[1]:  # transpose the narrower operand: xᵀ (K, rows) · g
        dk = nn_dot(barrier(x2.T), g2)
    else:  # (gᵀ (N, rows) · x)ᵀ
        dk = barrier(barrier(nn_dot(barrier(g2.T), x2)).T)
    return dx.astype(x.dtype), dk.astype(kernel.dtype)


dense_matmul.defvjp(_forward, _backward)


def dense_dot_general(lhs, rhs, dimension_numbers, precision=None, preferred_element_type=None):
    """`lax.dot_general` for `nn.Dense(..., dot_general=dense_dot_general)`: the dense layer's
    contraction (last axis of lhs with the kernel's first) goes through `dense_matmul`, any other
    through lax.dot_general unchanged."""
    dense = (((lhs.ndim - 1,), (0,)), ((), ()))
    if preferred_element_type is None and rhs.ndim == 2 and _same_dims(dimension_numbers, dense):
        return dense_matmul(lhs, rhs, precision)
    return jax.lax.dot_general(lhs, rhs, dimension_numbers, precision=precision,
                               preferred_element_type=preferred_element_type)


def _same_dims(a, b) -> bool:
    return tuple(tuple(tuple(int(i) for i in d) for d in part) for part in a) == \
        tuple(tuple(tuple(int(i) for i in d) for d in part) for part in b)
