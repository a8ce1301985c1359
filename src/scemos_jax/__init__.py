"""scemos_jax: SceMoS (scene-aware motion synthesis with geometry-grounded tokens) in JAX/Flax."""

__version__ = "0.1.0"
