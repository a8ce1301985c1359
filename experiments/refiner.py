"""Trajectory refiner (root velocities from root-invariant features). Variants: paper (default),
released, synthetic, tiny.

The refiner trains on a tokenizer's reconstructions: `--config.tokenizer_workdir=W_VQ`.
"""

import common

VARIANTS = ("paper", "released", "synthetic", "tiny")


def get_config(arg=None):
    variant = common.check_variant(arg, VARIANTS)
    c = common.base_config("refiner")
    c.variant = variant
    c.tokenizer_workdir = ""
    c.total_steps = 100_000
    c.batch_size = 128
    c.optimizer.lr = 1e-4

    m = c.model = type(c)()
    m.width = 256
    m.num_stacks = 2
    m.depth = 3
    m.dilation_growth = 3
    m.norm = "none"
    m.act = "relu"
    m.causal = False
    m.use_root_height = False
    m.loss = type(c)()
    m.loss.lambda_r = 1.0  # L1 on the root velocity
    m.loss.lambda_v = 1.0  # L1 on its temporal difference

    if variant == "released":
        c.optimizer.name = "adamw"
        c.optimizer.lr = 7e-5
        m.norm = "layer"
        m.act = "silu"
    elif variant == "synthetic":
        c.total_steps = 20_000
        c.batch_size = 64
        c.log_every = 50
        c.checkpoint_every = 2_000
        c.optimizer.name = "adamw"
        c.optimizer.lr = 3e-4
        c.optimizer.warmup_steps = 500
        c.optimizer.decay = "cosine"
        m.width = 128
    elif variant == "tiny":
        common.make_tiny(c)
        m.width = 32
        m.num_stacks = 1
        m.depth = 1
    return c
