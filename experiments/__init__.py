"""Experiment configs (`get_config(variant)` per file), shipped with the package as `scemos_jax.experiments`.

Name one as a path (`experiments/tokenizer.py:tiny`) or by its name (`tokenizer:tiny`); see `scemos_jax.configs`.
"""
