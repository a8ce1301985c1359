"""Subcommands of `scemos`, one module each (see scemos_jax/cli.py for the contract)."""
