"""Benchmarks behind `scemos bench NAME`. Each module here defines `HELP` and `run(args) -> list[dict]`.

`args` carries `config` (a spec string or None) and `config_overrides`. Results are printed as one
JSON line each. Benchmarks measure; tests check correctness (no timed tests). Modules named `_*` are
not benchmarks but what benchmarks and tests share: random batches of a task's shapes
(`_random_batches.py`) and random-weight generation models (`_random_models.py`).
"""
