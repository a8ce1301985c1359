"""Global motion planner (causal transformer over motion tokens). Variants: paper (default),
released, synthetic, tiny.

The planner trains on the tokens of a trained tokenizer: `--config.tokenizer_workdir=W_VQ`.
"""

import common

VARIANTS = ("paper", "released", "synthetic", "tiny")


def get_config(arg=None):
    variant = common.check_variant(arg, VARIANTS)
    c = common.base_config("planner")
    c.variant = variant
    c.tokenizer_workdir = ""  # the VQ-VAE workdir whose tokens this planner learns
    c.tokenizer_checkpoint = "latest"  # whose tokens: its newest checkpoint's, or "best" (by validation loss)
    c.batch_size = 32  # the paper (SceMoS, CVPR 2026)
    c.total_steps = 300_000
    c.optimizer.name = "adamw"
    c.optimizer.lr = 1e-4
    c.optimizer.warmup_steps = 2_000
    c.optimizer.decay = "cosine"
    c.optimizer.clip_norm = 1.0

    c.data.sequence_tokens = 40  # context (19) + one window (20) + the end token
    c.data.text_len = 32  # text feature positions

    # Model keys are those of scemos_jax.models.registry; bev_encoder follows encoders.bev.
    m = c.model = type(c)()
    m.codebook_size = 1024  # the tokenizer's K (the head adds the end token)
    m.num_layers = 8
    m.num_heads = 8
    m.width = 512
    m.mlp_ratio = 4
    m.dropout = 0.1
    m.max_len = 128
    m.num_bev_tokens = 49  # 7x7
    m.bev_cnn_widths = (32, 64, 128, 256, 256)
    m.bev_cnn_dim = 256
    m.goal_input = False  # True: a body-frame goal (left, forward) is an extra condition (docs/models.md)
    m.goal_grid = 16  # the goal head's cells per side of the overhead view (50 cm at 8 m)
    m.goal_widths = (32, 64, 64, 64)
    m.loss = type(c)()
    m.loss.p_drop_text = 0.1  # classifier-free guidance: each condition dropped in training
    m.loss.p_drop_bev = 0.1
    m.loss.p_drop_both = 0.0  # both dropped together: the branch that guidance subtracts
    m.loss.goal_weight = 0.0  # auxiliary goal head (where the span ends, how long it lasts)
    m.loss.goal_augment = "none"  # "mirror" / "square": the goal head's views mirrored (or also turned) at random
    # Training draws of the planner rows (train/input_pipeline.py): chunk starts inside annotations, rows
    # started from BOS (context dropped), navigation spans oversampled. Not under `data`: the data
    # block feeds the cache and pipeline hashes, and these only change the planner's training.
    c.rows = type(c)()
    c.rows.p_inner_start = 0.0
    c.rows.p_bos = 0.0
    c.rows.nav_weight = 1.0
    c.sampling = type(c)()
    c.sampling.guidance_scale = 2.5
    c.sampling.temperature = 1.0
    c.sampling.top_k = 0

    if variant == "released":
        c.optimizer.lr = 7e-5
        c.optimizer.warmup_steps = 0
        c.optimizer.decay = "constant"
        m.num_layers = 12
        m.loss.p_drop_text = 0.0  # no guidance
        m.loss.p_drop_bev = 0.0
        c.sampling.guidance_scale = 1.0
        c.scene.radius = 1.0
    elif variant == "synthetic":
        c.total_steps = 30_000
        c.log_every = 50
        c.checkpoint_every = 2_000
        c.optimizer.lr = 3e-4
        c.optimizer.warmup_steps = 500
        m.codebook_size = 512
        m.num_layers = 4
        m.num_heads = 4
        m.width = 256
    elif variant == "tiny":
        common.make_tiny(c)
        m.codebook_size = 32
        m.num_layers = 2
        m.num_heads = 2
        m.width = 32
        m.max_len = 40
        m.bev_cnn_widths = (8, 16)
        m.bev_cnn_dim = 16
        m.dropout = 0.0
        c.data.text_len = 8
        c.data.bev_size = 32
        c.encoders.bev_dim = 16
    if variant in ("synthetic", "tiny"):
        common.use_overhead_view(c.data, c.encoders)  # the paper keeps the corner view
        # supervision that needs the scene (docs/decisions.md); the paper configs keep its recipe
        m.loss.p_drop_both = 0.1
        # tiny keeps no goal head: its random-weight models (generation tests) keep their parameters.
        # synthetic: the goal head reads where the span ends off the overhead view, and the plan is
        # conditioned on that goal (the true one in training, the head's estimate in generation)
        m.loss.goal_weight = 1.0 if variant == "synthetic" else 0.0
        m.goal_input = variant == "synthetic"
        c.rows.p_inner_start = 0.5
        c.rows.p_bos = 0.15
        c.rows.nav_weight = 3.0
    return c
