"""Keys every experiment shares: run length, logging, checkpoints, optimiser, data and scene.

Each experiment file (`tokenizer.py`, `planner.py`, ...) starts from `base_config()` and changes what
differs; variants (`paper`, `released`, `synthetic`, `tiny`, ablations) are a few lines each.
"""

import ml_collections


def base_config(task: str) -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.task = task  # which train/task_*.py adapter trains this config
    c.variant = "paper"
    c.seed = 0
    c.total_steps = 700_000
    c.batch_size = 128  # global, over all devices and hosts
    c.log_every = 100
    c.checkpoint_every = 5_000
    c.keep_checkpoints = 3
    c.checkpoint_async = False  # orbax saves in the background while training goes on
    c.eval_every = 0  # steps between validation losses (0: none); the best state goes to checkpoints_best/
    c.eval_batches = 8  # the fixed validation set: the first full batches of the val split
    c.plot_every_checkpoint = True
    # Fine-tuning (train/finetune.py): start from a trained model's variables (a .safetensors file
    # of `scemos export-weights`) and train only some of its top-level modules ("decoder"; comma-
    # separated; "" trains every parameter). With train_only set, the other collections (the
    # codebook) stay as loaded, so a tokenizer whose encoder and codebook are frozen keeps its tokens.
    c.init_from = ""
    c.train_only = ""

    c.optimizer = ml_collections.ConfigDict()
    c.optimizer.name = "adam"  # "adam" | "adamw"
    c.optimizer.lr = 1e-5
    c.optimizer.weight_decay = 0.0
    c.optimizer.warmup_steps = 0
    c.optimizer.decay = "constant"  # "constant" | "cosine"
    c.optimizer.final_lr_fraction = 0.0  # cosine ends at lr * this
    c.optimizer.clip_norm = 0.0  # 0 disables global-norm clipping
    c.optimizer.b1 = 0.9
    c.optimizer.b2 = 0.999

    c.data = ml_collections.ConfigDict()
    c.data.root = ""  # dataset folder (docs/dataset_format.md); set with --config.data.root=DATA
    c.data.split = "train"
    c.data.cache_dir = ""  # derived-data cache; "" means DATA/cache
    c.data.window_stride = 4  # model frames between training-window starts (one token)
    c.data.fps = 10
    c.data.root_feature_bias = 5.0  # root channels' std divided by it in the stats (HumanML3D); 1 = plain
    c.data.window = 80  # model frames per training window
    c.data.tokens_per_window = 20
    c.data.frames_per_token = 4
    c.data.bev_stride = 20  # tokens between BEV re-captures (a window)
    c.data.bev_capture_stride = 10  # capture frames between cached BEV renders (a window uses the one at or before its start)
    c.data.bev_spp = 4  # samples per pixel of cached BEV renders
    c.data.cache_heightmaps = False  # True: ray-cast per-frame height maps once in `scemos prepare`
    c.data.bev_size = 224
    c.data.bev_extent = 8.0  # metres, the overhead view's side (12.5 cm pixels at 64 px)
    c.data.num_workers = 0  # grain worker processes (0: in-process)
    c.data.prefetch = 2
    c.data.shuffle_seed = 0

    c.scene = ml_collections.ConfigDict()
    c.scene.repr = "heightmap"  # "none" | "heightmap" | "voxel"
    c.scene.fusion = "concat"  # "concat" | "film" | "cross_attention"
    c.scene.grid = 32  # height-map cells per side
    c.scene.radius = 0.6  # metres around the root
    c.scene.ceiling_cut = 2.0  # metres; geometry above is ignored
    c.scene.voxel_height = 1.2  # A3: metres of the local occupancy column (0 to 1.2 m up, as TRUMANS)

    c.encoders = ml_collections.ConfigDict()
    c.encoders.text = "minilm"  # "minilm" (offline default) | "t5"
    c.encoders.text_dim = 384
    c.encoders.text_checkpoint = ""
    c.encoders.bev = "cnn"  # "cnn" (trained with the planner) | "dinov2"
    c.encoders.bev_dim = 768
    c.encoders.bev_checkpoint = ""
    c.encoders.bev_view = "corner"  # "corner" (the paper's Mitsuba view) | "overhead" (start-centred, heading-up)
    return c


def use_overhead_view(data: ml_collections.ConfigDict, encoders: ml_collections.ConfigDict) -> None:
    """The overhead BEV (docs/scene_sensing.md): a render at every token start (12 capture frames =
    4 model frames at 30 fps capture, 10 fps model), so any chunk start reads the view of its own
    first frame, and generation re-captures it every 5 tokens (2 s) instead of once a window."""
    encoders.bev_view = "overhead"
    data.bev_capture_stride = 12
    data.bev_stride = 5


def check_variant(arg, variants) -> str:
    name = arg or "paper"
    if name not in variants:
        raise ValueError(f"unknown variant {name!r}; choose one of {', '.join(variants)}")
    return name


def make_tiny(c: ml_collections.ConfigDict) -> None:
    """Shrink the run so that it trains in seconds on a CPU (tests, smoke runs)."""
    c.total_steps = 20
    c.batch_size = 8
    c.log_every = 1
    c.checkpoint_every = 10
    c.keep_checkpoints = 2
    c.optimizer.name = "adamw"
    c.optimizer.lr = 1e-3
    c.optimizer.warmup_steps = 2
    c.optimizer.decay = "cosine"
    c.optimizer.clip_norm = 1.0
