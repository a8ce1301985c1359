"""The `scemos` command. Each subcommand lives in `scemos_jax/commands/<name>.py`.

A command module defines `NAME` (the subcommand, e.g. "check-data"), `HELP` (one line),
`add_arguments(parser)` and `run(args) -> int`. Modules are discovered, so adding a command
never edits this file. The command line only parses and delegates.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import pkgutil
import sys

from scemos_jax import commands as _commands_pkg
from scemos_jax.errors import ScemosError

# OS errors that come from the user's machine (permissions, a read-only or full disk), not from a
# bug: reported in one line naming the file, like a ScemosError.
_ENVIRONMENT_ERRNOS = {errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.ENOTDIR,
                       errno.EISDIR}


def _command_modules():
    for info in sorted(pkgutil.iter_modules(_commands_pkg.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{_commands_pkg.__name__}.{info.name}")
        if hasattr(module, "NAME") and hasattr(module, "run"):
            yield module


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="scemos",
        description="SceMoS in JAX: scene-aware 3D human motion synthesis.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in _command_modules():
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    # `--config.key=value` overrides are passed through to commands that take a config.
    overrides = [a for a in extra if a.startswith("--config.")]
    unknown = [a for a in extra if not a.startswith("--config.")]
    if unknown:
        parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    args.config_overrides = overrides
    try:
        code = int(args._run(args) or 0)
        sys.stdout.flush()  # a reader that went away (`scemos check-data D | head`) shows here, not at exit
        return code
    except BrokenPipeError:
        # Say nothing more, and keep Python from reporting the closed pipe when it flushes at exit.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, as a tool killed by the closed pipe
    except ScemosError as exc:
        print(f"scemos {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        if exc.errno not in _ENVIRONMENT_ERRNOS:
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"scemos {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"scemos {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
