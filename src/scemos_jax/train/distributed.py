"""Multi-host runs on JAX's own runtime: `jax.distributed.initialize` from the command line or the environment.

`scemos train` and `scemos pipeline` take the same flags (each also read from an environment
variable, the flag winning):

    --coordinator HOST:PORT   SCEMOS_COORDINATOR     process 0's address, the same on every process
    --num-processes N         SCEMOS_NUM_PROCESSES   how many processes take part
    --process-id I            SCEMOS_PROCESS_ID      this process, 0..N-1
    --distributed auto        SCEMOS_DISTRIBUTED     let JAX detect the cluster (Cloud TPU, SLURM, Open MPI)

The three explicit ones go together; `auto` takes none of them. Neither: one process, no
initialisation. `initialize(args)` must run before anything touches a JAX device.
"""

from __future__ import annotations

import os
from typing import Mapping

import numpy as np

from scemos_jax.errors import ScemosError

# (argparse dest, flag, environment variable)
_FIELDS = (("coordinator", "--coordinator", "SCEMOS_COORDINATOR"),
           ("num_processes", "--num-processes", "SCEMOS_NUM_PROCESSES"),
           ("process_id", "--process-id", "SCEMOS_PROCESS_ID"))
_AUTO = ("distributed", "--distributed", "SCEMOS_DISTRIBUTED")


def add_arguments(parser) -> None:
    group = parser.add_argument_group("several processes (hosts)", "see docs/training.md; each flag may also "
                                      "come from its environment variable")
    group.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                       help="address of process 0, the same on every process (SCEMOS_COORDINATOR)")
    group.add_argument("--num-processes", default=None, metavar="N",
                       help="number of processes in the run (SCEMOS_NUM_PROCESSES)")
    group.add_argument("--process-id", default=None, metavar="I",
                       help="this process's index, 0..N-1 (SCEMOS_PROCESS_ID)")
    group.add_argument("--distributed", default=None, metavar="auto",
                       help="'auto': JAX detects the cluster (Cloud TPU, SLURM, Open MPI) (SCEMOS_DISTRIBUTED)")


def _given(args, dest: str, env: str, environ: Mapping[str, str]) -> tuple[str | None, str]:
    """(value, where it came from) of one setting: the flag, else the environment variable."""
    value = getattr(args, dest, None)
    if value not in (None, ""):
        return str(value), "--" + dest.replace("_", "-")
    value = environ.get(env, "")
    return (value, env) if value != "" else (None, "")


def _int(value: str, where: str, lowest: int) -> int:
    try:
        number = int(value)
    except ValueError:
        raise ScemosError(f"{where}={value!r}: must be an integer") from None
    if number < lowest:
        raise ScemosError(f"{where}={number}: must be >= {lowest}")
    return number


def settings(args, environ: Mapping[str, str] = os.environ) -> dict | None:
    """The keyword arguments of `jax.distributed.initialize` this run asks for ({} for `auto`), or
    None for a one-process run; a half-given or malformed setting is a one-line ScemosError."""
    auto, auto_where = _given(args, _AUTO[0], _AUTO[2], environ)
    given = {dest: _given(args, dest, env, environ) for dest, _, env in _FIELDS}
    named = [where for value, where in given.values() if value is not None]
    if auto is not None:
        if auto != "auto":
            raise ScemosError(f"{auto_where}={auto!r}: the only value is 'auto' (JAX detects the cluster)")
        if named:
            raise ScemosError(f"{auto_where} auto lets JAX detect the cluster; drop {', '.join(named)}, "
                              "or drop --distributed and give all of --coordinator, --num-processes, --process-id")
        return {}
    if not named:
        return None
    missing = [f"{flag} (or {env})" for dest, flag, env in _FIELDS if given[dest][0] is None]
    if missing:
        raise ScemosError(f"{named[0]} needs {' and '.join(missing)} too; or use --distributed auto on a "
                          "cluster JAX detects")
    (coordinator, c_where), (count, n_where), (index, i_where) = (given[d] for d, _, _ in _FIELDS)
    host, _, port = coordinator.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ScemosError(f"{c_where}={coordinator!r}: must be HOST:PORT, e.g. 10.0.0.1:1234")
    num_processes = _int(count, n_where, 1)
    process_id = _int(index, i_where, 0)
    if process_id >= num_processes:
        raise ScemosError(f"{i_where}={process_id}: must be below {n_where}={num_processes} (0..{num_processes - 1})")
    return {"coordinator_address": coordinator, "num_processes": num_processes, "process_id": process_id}


def initialize(args, environ: Mapping[str, str] = os.environ) -> None:
    """Join the multi-process run `args` / the environment ask for (nothing for one process).

    Call it before any JAX computation: JAX fixes the device set when its backend first starts.
    """
    kwargs = settings(args, environ)
    if kwargs is None:
        return
    import jax

    if jax.distributed.is_initialized():  # a second command in the same Python process (tests, notebooks)
        return
    try:
        jax.distributed.initialize(**kwargs)
    except (RuntimeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if not kwargs:
            raise ScemosError(f"--distributed auto: {first} (JAX detects Cloud TPU, SLURM and Open MPI; elsewhere "
                              "give --coordinator, --num-processes and --process-id)") from exc
        raise ScemosError(f"jax.distributed.initialize (process {kwargs['process_id']} of {kwargs['num_processes']}, "
                          f"coordinator {kwargs['coordinator_address']}) failed: {first}") from exc


def is_main() -> bool:
    """Process 0: the one that writes a run's shared files (logs, config, markers)."""
    import jax

    return jax.process_index() == 0


def barrier(name: str) -> None:
    """Every process waits here until all have reached `name` (nothing to wait for with one)."""
    import jax

    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def fewest(count: int) -> int:
    """The smallest `count` any process holds (`count` itself with one process)."""
    import jax

    if jax.process_count() == 1:
        return int(count)
    from jax.experimental import multihost_utils

    return int(multihost_utils.process_allgather(np.int32(count)).min())
