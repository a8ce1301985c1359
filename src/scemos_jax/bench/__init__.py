"""Benchmarks behind `scemos bench NAME`. Each module here defines `HELP` and `run(args) -> list[dict]`.

`args` carries `config` (a spec string or None) and `config_overrides`. Results are printed as one
JSON line each. Benchmarks measure; tests check correctness (no timed tests).
"""
