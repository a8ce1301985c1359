"""Scene-aware generation: the recursive inference loop (loop.py), sampling and guidance
(sampling.py), batch scene sensing (sensing.py), free starts (start.py), model loading (load.py),
exported weights (weights.py) and the `generate(...)` API (api.py). See docs/generation.md."""

from scemos_jax.generate.api import Ablations, GeneratedMotion, generate
from scemos_jax.generate.load import Models, load_exported, load_models
from scemos_jax.generate.sampling import Sampling
from scemos_jax.generate.start import free_start

__all__ = ["Ablations", "GeneratedMotion", "Models", "Sampling", "free_start", "generate", "load_exported", "load_models"]
