"""Motion evaluator (the feature extractor behind FID and Diversity, trained on the training split
only). Variants: paper (default), released (same as paper: the evaluator is ours), synthetic, tiny.
"""

import common

VARIANTS = ("paper", "released", "synthetic", "tiny")


def get_config(arg=None):
    variant = common.check_variant(arg, VARIANTS)
    c = common.base_config("evaluator")
    c.variant = variant
    c.total_steps = 50_000
    c.batch_size = 64
    c.optimizer.name = "adamw"
    c.optimizer.lr = 1e-4
    c.optimizer.warmup_steps = 1_000
    c.optimizer.decay = "cosine"

    m = c.model = type(c)()
    c.data.text_len = 32
    m.input_dim = 263
    m.width = 512
    m.embed_dim = 512
    m.num_layers = 4
    m.num_heads = 8
    m.dropout = 0.1
    m.temperature = 0.07  # contrastive motion-text loss (initial value when learned)
    m.learn_temperature = True

    if variant == "synthetic":
        c.total_steps = 10_000
        c.log_every = 50
        c.checkpoint_every = 1_000
        m.width = 256
        m.embed_dim = 256
        m.num_layers = 2
        m.num_heads = 4
    elif variant == "tiny":
        common.make_tiny(c)
        m.width = 32
        m.embed_dim = 16
        m.num_layers = 1
        m.num_heads = 2
        m.dropout = 0.0
        c.data.text_len = 8
    return c
