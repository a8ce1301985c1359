"""Random-weight `Models` built from the experiment configs: for `scemos bench generate` and the
tests (timing needs only the shapes and the arithmetic, not trained weights). Variables come from `jax.eval_shape` of the real
initialisers filled with seeded noise, so no initialiser has to be compiled."""

from __future__ import annotations

import jax
import numpy as np

from scemos_jax.configs import load_config
from scemos_jax.generate.load import Models, bev_view_fields
from scemos_jax.motion.layout import FEATURE_DIM
from scemos_jax.motion.normalize import NormStats


def random_variables(abstract, seed: int):
    """Seeded values for an abstract variable tree: norm scales ~1, biases 0, weights N(0, 1/fan_in)."""
    rng = np.random.default_rng(seed)

    def fill(path, leaf):
        name = jax.tree_util.keystr(path)
        if "scale" in name:
            return (1.0 + 0.05 * rng.standard_normal(leaf.shape)).astype(leaf.dtype)
        if "bias" in name:
            return np.zeros(leaf.shape, leaf.dtype)
        if "cluster_size" in name:
            return np.ones(leaf.shape, leaf.dtype)
        fan_in = int(np.prod(leaf.shape[:-1])) if len(leaf.shape) > 1 else 1
        return (rng.standard_normal(leaf.shape) / np.sqrt(max(fan_in, 1))).astype(leaf.dtype)

    return jax.tree_util.tree_map_with_path(fill, abstract)


def _variables(config, seed: int):
    from scemos_jax.bench._random_batches import random_batch
    from scemos_jax.train.tasks import get_task

    task = get_task(config)
    batch = random_batch(task.batch_spec, 1, np.random.default_rng(seed))
    return random_variables(jax.eval_shape(task.init_variables, jax.random.PRNGKey(seed), batch), seed)


def random_models(variant: str = "paper", text_encoder=None, seed: int = 0) -> Models:
    """Models of `variant` of the shipped configs tokenizer, planner and refiner, with random weights.

    text_encoder: anything with `.encode(texts, max_length)`; its width must be the planner config's
    encoders.text_dim (MiniLM's 384 by default). Statistics are identity (mean 0, std 1).
    """
    from scemos_jax.models.registry import build_model

    vq_cfg = load_config(f"tokenizer:{variant}")
    pl_cfg = load_config(f"planner:{variant}")
    rf_cfg = load_config(f"refiner:{variant}")
    if text_encoder is None:
        from scemos_jax.encoders.text import load_text_encoder

        text_encoder = load_text_encoder("minilm")
    pl_cfg.encoders.text_dim = int(getattr(text_encoder, "dim", pl_cfg.encoders.text_dim))
    pl_cfg.model.codebook_size = int(vq_cfg.model.codebook_size)
    planner = build_model("planner", pl_cfg)
    data = pl_cfg.data
    window = int(data.tokens_per_window)
    # Small velocities keep random-weight motions inside the room (std 0.1 on every channel).
    stats = NormStats(mean=np.zeros(FEATURE_DIM, np.float32), std=np.full(FEATURE_DIM, 0.1, np.float32))
    # On the device, as restored checkpoints are (numpy leaves would be copied in on every call).
    vq_vars, pl_params, rf_params = jax.device_put((_variables(vq_cfg, seed), _variables(pl_cfg, seed + 1)["params"],
                                                    _variables(rf_cfg, seed + 2)["params"]))
    return Models(
        tokenizer=build_model("tokenizer", vq_cfg), tokenizer_vars=vq_vars,
        planner=planner, planner_params=pl_params,
        refiner=build_model("refiner", rf_cfg), refiner_params=rf_params,
        stats=stats, text_encoder=text_encoder, image_encoder=None,
        fps=float(vq_cfg.data.fps), grid=int(vq_cfg.scene.grid), radius=float(vq_cfg.scene.radius),
        ceiling_cut=float(vq_cfg.scene.ceiling_cut), text_len=int(data.text_len), bev_size=int(data.bev_size),
        window_tokens=window, context_tokens=int(data.sequence_tokens) - 1 - window,
        bev_every=int(data.bev_stride), sampling=dict(pl_cfg.sampling.to_dict()), **bev_view_fields(pl_cfg),
        encoders={"text": str(pl_cfg.encoders.text), "bev": str(pl_cfg.encoders.bev), "pretrained_weights": False},
        workdir=f"random:{variant}")
