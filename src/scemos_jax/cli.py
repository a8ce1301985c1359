"""The `scemos` command. Each subcommand lives in `scemos_jax/commands/<name>.py`.

A command module defines `NAME` (the subcommand, e.g. "check-data"), `HELP` (one line),
`add_arguments(parser)` and `run(args) -> int`, and `TAKES_CONFIG_OVERRIDES = True` when it reads
`args.config_overrides` (any other command refuses `--config.*`). Modules are discovered, so adding a command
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


def _takes_config(name: str) -> bool:
    return any(m.NAME == name and getattr(m, "TAKES_CONFIG_OVERRIDES", False) for m in _command_modules())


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
        p.set_defaults(_run=module.run, _module=module)
    return parser


def split_overrides(argv: list[str]) -> tuple[list[str], list[str]]:
    """(the other arguments, the config overrides as "key=value" / "key" strings), in the syntax of
    ml_collections' config flags: `--config.key=value`, `--config.key value`, `--config.flag` (a bool
    set true) and `--noconfig.flag` (set false)."""
    rest, overrides, i = [], [], 0
    while i < len(argv):
        arg = argv[i]
        if arg.startswith("--noconfig."):
            key = arg[len("--noconfig."):]
            if not key or "=" in key:
                raise ScemosError(f"bad override {arg!r}: --noconfig.FLAG takes no value")
            overrides.append(f"{key}=false")
        elif arg.startswith("--config."):
            item = arg[len("--config."):]
            if "=" not in item and i + 1 < len(argv) and not argv[i + 1].startswith("--"):
                item, i = f"{item}={argv[i + 1]}", i + 1
            overrides.append(item)
        else:
            rest.append(arg)
        i += 1
    return rest, overrides


def _print_config_keys(command_argv: list[str]) -> None:
    """After `--help` of a command given `--config SPEC`: the keys it may override, with their values."""
    from scemos_jax import configs

    spec = next((command_argv[i + 1] for i, a in enumerate(command_argv[:-1]) if a == "--config"), None)
    spec = spec or next((a.split("=", 1)[1] for a in command_argv if a.startswith("--config=")), None)
    if not spec:
        print("\n(give --config SPEC with --help to list that config's overridable keys)")
        return
    try:
        flat = configs.flatten(configs.load_config(spec))
    except ScemosError as exc:
        print(f"\n(cannot list the keys of {spec}: {exc})")
        return
    print(f"\nconfig keys of {spec} (override with --config.KEY=VALUE, --config.FLAG, --noconfig.FLAG):")
    for key, value in flat.items():
        print(f"  {key} = {value!r}")


def _closed_pipe() -> int:
    """The reader of stdout went away: say nothing more, and keep Python from reporting the closed
    pipe when it flushes at exit."""
    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 141  # 128 + SIGPIPE, as a tool killed by the closed pipe


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        argv, overrides = split_overrides(argv)
    except ScemosError as exc:
        parser.error(str(exc))
    try:
        try:
            args, unknown = parser.parse_known_args(argv)
        except SystemExit:
            if any(a in ("-h", "--help") for a in argv) and len(argv) > 1 and _takes_config(argv[0]):
                _print_config_keys(argv)
            sys.stdout.flush()
            raise
    except BrokenPipeError:  # `scemos pipeline --help | head`
        return _closed_pipe()
    if unknown:
        parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    if overrides and not getattr(args._module, "TAKES_CONFIG_OVERRIDES", False):
        parser.error(f"scemos {args.command} takes no config: --config.{overrides[0].split('=')[0]} does not apply")
    args.config_overrides = [f"--config.{o}" for o in overrides]
    try:
        code = int(args._run(args) or 0)
        sys.stdout.flush()  # a reader that went away (`scemos check-data D | head`) shows here, not at exit
        return code
    except BrokenPipeError:
        return _closed_pipe()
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
