"""Geometry-grounded motion tokenizer (conditional VQ-VAE). Variants: paper (default), released,
synthetic, tiny, and the ablations a1, a2_16, a2_64, a3_voxel, a4_film, a4_xattn, noncausal.

Usage: scemos train --config experiments/tokenizer.py:tiny --workdir W --config.data.root=DATA
"""

import common

VARIANTS = ("paper", "released", "synthetic", "tiny",
            "a1", "a2_16", "a2_64", "a3_voxel", "a4_film", "a4_xattn", "noncausal")


def get_config(arg=None):
    variant = common.check_variant(arg, VARIANTS)
    c = common.base_config("tokenizer")
    c.variant = variant

    # The paper (SceMoS, CVPR 2026), Loss & Training: Adam 1e-5, batch 128, ~700k iterations.
    # Model keys are those of scemos_jax.models.registry (docs/models.md); scene.repr/fusion/grid
    # come from the top-level `scene` block so data and model never disagree.
    m = c.model = type(c)()
    m.input_dim = 263
    m.width = 512
    m.codebook_size = 1024  # K
    m.code_dim = 512  # D
    m.down_t = 2  # two stride-2 stages: 80 frames -> 20 tokens
    m.depth = 3  # residual blocks per stage
    m.dilation_growth = 3
    m.norm = "none"  # "none" | "layer" | "group"
    m.act = "relu"  # "relu" | "silu" | "gelu"
    m.causal = True  # decoder causal in time (docs/models.md)
    m.encoder_causal = False
    m.ema_decay = 0.99
    m.dead_fraction = 0.02  # a code whose EMA usage is below this share of Σc/K is re-seeded (models/quantizer.py)
    m.scene = type(c)()
    m.scene.proj_dim = 0  # 0: the raw flattened map joined to each token (the paper's concatenation)
    m.scene.cell_dim = 128  # cross-attention cell width
    m.scene.cell_patch = 1
    m.scene.voxel_widths = (16, 32, 64)
    m.scene.fusion_heads = 4
    m.loss = type(c)()
    m.loss.lambda_rec = 1.0
    m.loss.lambda_vel = 0.5
    m.loss.beta = 0.1  # commitment weight
    # The integrated root over the window (metres, radians): what the per-frame velocity terms cannot see.
    m.loss.lambda_root_pos = 2.0
    m.loss.lambda_root_yaw = 1.0

    if variant == "released":
        c.optimizer.name = "adamw"
        c.optimizer.lr = 7e-5
        c.optimizer.weight_decay = 0.0
        m.norm = "layer"
        m.act = "silu"
        c.scene.radius = 1.0
    elif variant == "synthetic":
        c.total_steps = 40_000
        c.batch_size = 64
        c.log_every = 50
        c.checkpoint_every = 2_000
        c.optimizer.name = "adamw"
        c.optimizer.lr = 2e-4
        c.optimizer.warmup_steps = 1_000
        c.optimizer.decay = "cosine"
        c.optimizer.clip_norm = 1.0
        m.width = 256
        m.codebook_size = 512
        m.code_dim = 256
        m.depth = 2
    elif variant == "tiny":
        common.make_tiny(c)
        m.width = 32
        m.codebook_size = 32
        m.code_dim = 16
        m.depth = 1
        m.scene.cell_dim = 16
        m.scene.voxel_widths = (4, 8)
        c.scene.grid = 16  # the smallest grid the model accepts
    elif variant == "a1":
        c.scene.repr = "none"
    elif variant == "a2_16":
        c.scene.grid = 16
    elif variant == "a2_64":
        c.scene.grid = 64
    elif variant == "a3_voxel":
        c.scene.repr = "voxel"
        c.scene.grid = 16  # 16³ occupancy cells per token through the 3D conv encoder
    elif variant == "a4_film":
        c.scene.fusion = "film"
    elif variant == "a4_xattn":
        c.scene.fusion = "cross_attention"
    elif variant == "noncausal":
        m.causal = False
    return c
