"""The planner's weight-bandwidth floor in `scemos bench generate` reads exactly the per-token kernels."""

from scemos_jax.bench.generate import per_token_kernels, planner_weights_floor_s
from scemos_jax.bench._random_models import random_models


def test_per_token_kernels_are_the_blocks_and_the_head():
    models = random_models("tiny")
    p = models.planner
    w, mlp, k = p.width, p.width * p.mlp_ratio, p.codebook_size
    kernels = per_token_kernels(models.planner_params)
    assert all(m.ndim == 2 for m in kernels)
    # q, k, v, out (w x w each) and the MLP (w x mlp, mlp x w) per layer; the head predicts K codes + END.
    assert sum(m.size for m in kernels) == p.num_layers * (4 * w * w + 2 * w * mlp) + w * (k + 1)
    assert len(kernels) == 6 * p.num_layers + 1
    assert planner_weights_floor_s(models.planner_params, rows=2, tokens=20, repeats=1) > 0
