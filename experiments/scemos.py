"""The whole SceMoS pipeline in one config: blocks `data`, `encoders`, `tokenizer`, `planner`,
`refiner`, `evaluator`, `generate`, `evaluate` and the optional `baselines`.

Each model block IS the single-model config of its file (`tokenizer.py`, `planner.py`, ...), built by
that file's own `get_config(variant)`, so `scemos pipeline` trains exactly what `scemos train` would.
The top-level `data` and `encoders` blocks are copied into every model block when a stage runs
(scemos_jax.model_configs), so the models never disagree on the dataset, frame rate or encoders.

Variants: tiny (whole pipeline in a minute or two on a 2-core CPU), demo (`make demo`: synth +
pipeline + samples within 15 minutes there), synthetic (about two hours on the 2-core CPU sandbox, the
full procedural world), paper (the paper's model sizes and schedules).

Usage: scemos pipeline --config experiments/scemos.py:tiny --workdir W --config.data.root=DATA
"""

import importlib.util
import os

import ml_collections

VARIANTS = ("paper", "synthetic", "demo", "tiny")
_HERE = os.path.dirname(os.path.abspath(__file__))


def _load(name):
    spec = importlib.util.spec_from_file_location(f"scemos_block_{name}", os.path.join(_HERE, f"{name}.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # now, while this folder (for `import common`) is on sys.path
    return module


_BLOCKS = {name: _load(name) for name in ("tokenizer", "planner", "refiner", "evaluator")}


def _single(name, variant):
    """`get_config(variant)` of the sibling experiment file `name`.py."""
    return _BLOCKS[name].get_config(variant)


def _steps(block, total, log_every=None, checkpoint_every=None, batch=None):
    block.total_steps = total
    block.log_every = log_every or max(1, total // 20)
    block.checkpoint_every = checkpoint_every or max(1, total // 2)
    if batch:
        block.batch_size = batch


def get_config(arg=None):
    variant = arg or "paper"
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; choose one of {', '.join(VARIANTS)}")
    model_variant = {"paper": "paper", "synthetic": "synthetic", "demo": "tiny", "tiny": "tiny"}[variant]
    c = ml_collections.ConfigDict()
    c.variant = variant
    c.seed = 0
    # Which checkpoint of each model the later stages read (tokenize, the planner and refiner's tokens,
    # evaluate): "latest", or "best" by validation loss (needs eval_every > 0 in the model blocks).
    c.checkpoint = "latest"

    c.data = ml_collections.ConfigDict()
    c.data.root = ""  # the dataset folder: --config.data.root=DATA
    c.data.cache_dir = ""  # "" means DATA/cache
    c.data.fps = 10
    c.data.num_workers = 0

    # Offline defaults: MiniLM text features (384-d, pretrained), a BEV CNN trained with the planner.
    c.encoders = ml_collections.ConfigDict()
    c.encoders.text = "minilm"
    c.encoders.text_dim = 384
    c.encoders.text_checkpoint = ""
    c.encoders.bev = "cnn"
    c.encoders.bev_dim = 768
    c.encoders.bev_checkpoint = ""

    c.tokenizer = _single("tokenizer", model_variant)
    c.planner = _single("planner", model_variant)
    c.encoders.bev_view = c.planner.encoders.bev_view  # the planner variant's: "overhead" except for paper
    c.refiner = _single("refiner", model_variant)
    c.evaluator = _single("evaluator", model_variant)
    # The planner predicts the tokenizer's codes: one codebook size for both.
    c.planner.model.codebook_size = c.tokenizer.model.codebook_size

    c.generate = ml_collections.ConfigDict()
    c.generate.cfg_scale = float(c.planner.sampling.guidance_scale)
    c.generate.temperature = float(c.planner.sampling.temperature)
    c.generate.top_k = int(c.planner.sampling.top_k)
    c.generate.greedy = False
    c.generate.bev_every = 0  # 0: the planner config's data.bev_stride (one window)
    c.generate.batch = 8  # scenes per generation call
    # Goal steering (generate/steering.py): a bias toward tokens that bring the body nearer the goal
    # the planner was given; 0 is the planner alone. Only for a planner with a goal input.
    # (read off the variant's planner: overriding model.goal_input=false needs --config.generate.steer=0 too)
    c.generate.steer = 5.0 if bool(c.planner.model.get("goal_input", False)) else 0.0
    c.generate.approach = True  # steer a seat or bed goal to the floor beside it (generate/steering.py)
    c.generate.settle = True  # end the instruction once the body sits or lies still on that seat or bed (same file)
    c.generate.project = True  # move each frame's body out of the solids it is in (generate/projection.py)
    # motions sampled per case, the one a scene check prefers kept (generate/candidates.py); 1: the paper's one sample
    c.generate.candidates = 1

    c.evaluate = ml_collections.ConfigDict()
    c.evaluate.max_cases = 64  # manifest cases from the test split: every target case first, then in-place ones
    c.evaluate.max_frames = 240  # model frames per case at most (the annotation's length otherwise);
    # long enough that "walk to the sofa and sit down" reaches the sitting part (those spans run 10–20 s)
    c.evaluate.min_frames = 16
    c.evaluate.seed = 0
    c.evaluate.seeds = 3  # paired sampling seeds per case for the sampled rows (the strata's intervals)
    c.evaluate.teacher_forced = True  # the "teacher-forced GT tokens" row: the decoder (and refiner, without steering) on true tokens
    c.evaluate.shuffled_bev = True  # the "SceMoS, BEV shuffled across cases" row
    c.evaluate.without_refiner = True  # SceMoS's twin row, same samples with the other root ("with refiner" when steering)
    c.evaluate.oracle_goal = True  # the "SceMoS, oracle goal" row, for a planner with a goal input
    c.evaluate.unsteered = True  # the "SceMoS, no steering" row, when generate.steer > 0 (the planner alone)
    c.evaluate.one_candidate = True  # the "SceMoS, one candidate" row, when generate.candidates > 1
    c.evaluate.voxel = 0.02  # metres: the penetration grid (TRUMANS ships 2 cm voxels)

    # Optional baselines: A1 = the scene-agnostic tokenizer (scene.repr = none) with its own
    # planner and refiner, trained on the same data.
    c.baselines = ml_collections.ConfigDict()
    c.baselines.a1 = variant != "tiny"
    a1 = _single("tokenizer", model_variant)
    a1.scene.repr = "none"
    c.baselines.a1_tokenizer = a1

    if variant == "tiny":
        # A minute or two here: the tiny single-model configs (20 steps each), few cases.
        c.evaluate.max_cases = 8
        c.evaluate.max_frames = 40
        c.evaluate.seeds = 1
        c.generate.batch = 8
    elif variant == "demo":
        # Sized for `make demo` on a 2-core CPU (synth + every stage + samples < 15 min): tiny
        # widths, a few hundred steps each, so the models learn something from the small world.
        for block in (c.tokenizer, c.baselines.a1_tokenizer):
            _steps(block, 400, batch=16)
            block.model.width = 64
            block.model.codebook_size = 64
            block.model.code_dim = 32
            block.optimizer.lr = 5e-4
        c.planner.model.codebook_size = 64
        _steps(c.planner, 400, batch=16)
        c.planner.model.width = 64
        c.planner.model.num_heads = 4
        c.planner.optimizer.lr = 5e-4
        # the method's point: the goal head reads where to go off the overhead view, the plan
        # follows it (docs/decisions.md); the tiny single-model config keeps neither
        c.planner.model.loss.goal_weight = 1.0
        c.planner.model.goal_input = True
        c.planner.model.goal_widths = (16, 32, 32)  # the head's convs would otherwise dominate the step
        c.generate.steer = 5.0
        _steps(c.refiner, 200, batch=16)
        _steps(c.evaluator, 200, batch=16)
        c.evaluate.max_cases = 16
        c.evaluate.max_frames = 200
        c.evaluate.seeds = 1  # the demo's 15 minutes: one seed, intervals over cases only
    elif variant == "synthetic":
        # The real run (the whole pipeline on the synthetic world), sized to finish in about two
        # hours on the 2-core CPU sandbox (BENCHMARKS.md has the measured stage times): models
        # between demo and paper widths, a few
        # thousand steps each. The single-model `synthetic` configs keep their longer schedules for
        # machines with more cores.
        for block in (c.tokenizer, c.baselines.a1_tokenizer):
            _steps(block, 4000, log_every=50, checkpoint_every=500, batch=32)
            block.model.width = 128
            block.model.codebook_size = 256
            block.model.code_dim = 64
            block.optimizer.warmup_steps = 200
        c.planner.model.codebook_size = 256
        c.planner.model.width = 128
        c.planner.data.bev_size = 64  # the overhead view: 12.5 cm pixels over 8 m x 8 m around the body
        c.planner.data.text_len = 16
        c.planner.model.bev_cnn_widths = (32, 64, 128, 128)
        c.planner.model.bev_cnn_dim = 128
        c.planner.optimizer.warmup_steps = 200
        _steps(c.planner, 2500, log_every=50, checkpoint_every=500, batch=32)
        for block in (c.refiner, c.evaluator):
            _steps(block, 1000, log_every=50, checkpoint_every=500, batch=32)
            block.optimizer.warmup_steps = 100
        c.evaluate.max_cases = 200  # every navigation / at-target case of `synth --scenes 100` (~165) fits
        # four samples per case, the one settled at its goal kept (docs/generation.md, "Best of N
        # candidates"); the report keeps the single sample as the "SceMoS, one candidate" row
        c.generate.candidates = 4
    return c
