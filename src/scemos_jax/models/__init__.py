"""The four models as Flax modules (pure functions of their variables) and their builders.

    from scemos_jax.configs import load_config
    from scemos_jax.models import build_model
    config = load_config("tokenizer:tiny")
    tokenizer = build_model("tokenizer", config)   # the whole config: model + scene blocks
"""

from scemos_jax.models.evaluator import MotionEvaluator
from scemos_jax.models.planner import MotionPlanner
from scemos_jax.models.refiner import TrajectoryRefiner
from scemos_jax.models.registry import build_loss, build_model
from scemos_jax.models.tokenizer import MotionVQVAE

__all__ = ["MotionEvaluator", "MotionPlanner", "MotionVQVAE", "TrajectoryRefiner", "build_loss", "build_model"]
