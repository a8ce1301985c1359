"""What a command may replace, where it may write, and one writer per folder.

Every command that removes, replaces or writes into a folder goes through these rules:

- **Replace only what scemos made.** A folder or file is replaced only when the project recognises
  it as its own: a dataset whose every file belongs to the format (`dataset_strays`), a workdir
  whose `config.json` scemos wrote, a generated `.npz` or a report it wrote. Anything else is
  refused with one line that names what would be lost and says to pick an empty or new folder
  (`check_dataset_target`, `refuse_overwrite`).
- **Outputs apart from inputs.** An output that is, contains or lies inside one of the command's
  inputs is refused (`check_apart`): `import-joints SRC --out SRC --overwrite` must not delete SRC.
- **One writer per folder.** `folder_lock(folder)` holds `fcntl.flock` on `folder/.scemos-lock`
  (`target_lock(path)` on a sibling `.NAME.scemos-lock`, for a folder that is replaced as a whole,
  such as a dataset). A second process is refused with one line naming the folder and the pid
  that holds it. The kernel drops the lock when its holder dies, so a killed run never leaves a
  folder stuck; the lock file is removed when the holder finishes. Locks are re-entrant within a
  process (the pipeline holds its workdir while its stages lock theirs).

Nothing here deletes: moving aside (`free_name`) picks a free name, so an older copy is kept.
"""

from __future__ import annotations

import contextlib
import errno
import fnmatch
import json
import os
import pathlib
import re
import shutil
import socket
import sys
import threading
from typing import Iterable, Iterator, Mapping, Optional

from scemos_jax.errors import DataError, ScemosError

LOCK_NAME = ".scemos-lock"
LOCK_SUFFIX = ".scemos-lock"
PICK_ANOTHER = "pick an empty or new folder"


class FolderInUse(ScemosError):
    """Another process holds the folder's lock."""


class UnsafeOutput(ScemosError):
    """An output would overwrite or remove something scemos did not make, or overlaps an input."""


def real(path: os.PathLike | str) -> str:
    """Absolute path with symbolic links resolved (what two paths are compared by)."""
    return os.path.realpath(os.path.abspath(os.fspath(path)))


# ------------------------------------------------------------------------- outputs vs inputs


def overlap(out: os.PathLike | str, other: os.PathLike | str) -> Optional[str]:
    """"is", "contains" or "lies inside" when `out` overlaps `other`, else None."""
    a, b = real(out), real(other)
    if a == b:
        return "is"
    if b.startswith(a.rstrip(os.sep) + os.sep):
        return "contains"
    if a.startswith(b.rstrip(os.sep) + os.sep):
        return "lies inside"
    return None


def check_apart(out: os.PathLike | str, inputs: Mapping[str, Optional[os.PathLike | str]], *,
                what: str = "--out", allow_contains: bool = False) -> None:
    """Refuse an output that is, contains or lies inside one of `inputs` ({label: path}; None skipped).

    `allow_contains` for outputs that only add files to a folder (generate): writing beside an
    input's parent does not touch the input.
    """
    for label, path in inputs.items():
        if path is None or str(path) == "":
            continue
        how = overlap(out, path)
        if how is None or (how == "contains" and allow_contains):
            continue
        raise UnsafeOutput(f"{what} {out} {how} the input {label} ({path}); write the output to a folder "
                           "outside the inputs")


# ---------------------------------------------------------------------------------- datasets

_CACHE_PART = re.compile(r"^[a-z]+-[0-9a-f]{16}$")


def dataset_strays(path: os.PathLike | str, limit: int = 5) -> Optional[list[str]]:
    """None when `path` holds no scemos dataset.json; else the paths (relative, at most `limit`)
    under it that the dataset format does not define, so replacing the folder would lose them.

    The format's files (docs/dataset_format.md): dataset.json, motions/{joints.npy, sequences.json,
    extra/*.npy}, scenes/<id>/{scene.json, *.npz}, and the default feature cache cache/<part>-<key>/.
    """
    from scemos_jax.dataset.types import FORMAT_NAME

    root = pathlib.Path(path)
    try:
        meta = json.loads((root / "dataset.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        return None
    strays: list[str] = []

    def stray(rel: str) -> bool:
        strays.append(rel)
        return len(strays) >= limit

    for top in sorted(os.listdir(root)):
        p = root / top
        if top == "dataset.json" and p.is_file():
            continue
        if top == "motions" and p.is_dir() and not p.is_symlink():
            for name in sorted(os.listdir(p)):
                q = p / name
                if name in ("joints.npy", "sequences.json") and q.is_file():
                    continue
                if name == "extra" and q.is_dir() and not q.is_symlink():
                    bad = [f for f in sorted(os.listdir(q)) if not (f.endswith(".npy") and (q / f).is_file())]
                    if any(stray(f"motions/extra/{f}") for f in bad):
                        return strays
                    continue
                if stray(f"motions/{name}"):
                    return strays
            continue
        if top == "scenes" and p.is_dir() and not p.is_symlink():
            for sid in sorted(os.listdir(p)):
                q = p / sid
                if not q.is_dir() or q.is_symlink():
                    if stray(f"scenes/{sid}"):
                        return strays
                    continue
                bad = [f for f in sorted(os.listdir(q))
                       if not ((f == "scene.json" or f.endswith(".npz")) and (q / f).is_file())]
                if any(stray(f"scenes/{sid}/{f}") for f in bad):
                    return strays
            continue
        if top == "cache" and p.is_dir() and not p.is_symlink():
            bad = [f for f in sorted(os.listdir(p)) if not (_CACHE_PART.match(f) and (p / f).is_dir())]
            if any(stray(f"cache/{f}") for f in bad):
                return strays
            continue
        if stray(top):
            return strays
    return strays


def check_dataset_target(out: os.PathLike | str, overwrite: bool) -> None:
    """May a dataset be written to `out`? New or empty: yes. A dataset scemos wrote, holding
    nothing else: only with `overwrite`. Anything else (a file, a link, a user's folder, a dataset
    with other files in it): never, whatever `overwrite` says."""
    out = os.path.abspath(os.fspath(out))
    if os.path.islink(out):
        raise UnsafeOutput(f"{out}: is a symbolic link; give the folder it points to, or {PICK_ANOTHER}")
    if not os.path.exists(out):
        return
    if not os.path.isdir(out):
        raise UnsafeOutput(f"{out}: is a file, not a dataset folder; {PICK_ANOTHER}")
    if not os.listdir(out):
        return
    strays = dataset_strays(out)
    if strays is None:
        raise UnsafeOutput(f"{out}: already exists and is not a scemos dataset (no dataset.json); --overwrite "
                           f"replaces only a dataset scemos wrote: {PICK_ANOTHER}")
    if strays:
        raise UnsafeOutput(f"{out}: holds files that are not part of the scemos dataset ({', '.join(strays)}); "
                           f"--overwrite would delete them: move them out, or {PICK_ANOTHER}")
    if not overwrite:
        raise DataError(f"{out}: already exists; pass overwrite=True (--overwrite) to replace it")


# --------------------------------------------------------------------- files and workdirs


def read_json_object(path: os.PathLike | str) -> Optional[dict]:
    """The JSON object in `path`, or None when it is missing, unreadable or not an object."""
    try:
        value = json.loads(pathlib.Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


def refuse_overwrite(paths: Iterable[os.PathLike | str], *, ours: bool, what: str, where: str = "") -> None:
    """Raise when `ours` is False and any of `paths` exists: they would be overwritten, and scemos
    did not make them (`what` says what it would have made, e.g. "a training workdir")."""
    if ours:
        return
    there = [os.fspath(p) for p in paths if os.path.lexists(p)]
    if not there:
        return
    names = ", ".join(os.path.basename(p) or p for p in there[:5]) + (" ..." if len(there) > 5 else "")
    place = where or os.path.dirname(there[0])
    raise UnsafeOutput(f"{place}: is not {what} that scemos wrote, yet holds {names}, which this would overwrite; "
                       f"move them away, or {PICK_ANOTHER}")


def refuse_existing_file(path: os.PathLike | str, overwrite: bool) -> None:
    """An --out file the user named is replaced only with --overwrite (it may be anything of theirs)."""
    if os.path.isdir(path):
        raise UnsafeOutput(f"--out {path}: is a folder; name the file to write")
    if os.path.lexists(path) and not overwrite:
        raise UnsafeOutput(f"--out {path}: already exists; pass --overwrite to replace it, or name another file")


def remove_tree(path: os.PathLike | str, *, ours: bool, what: str) -> None:
    """Remove a folder scemos made (`ours`); anything else is refused, never removed."""
    if not os.path.lexists(path):
        return
    if not ours or os.path.islink(path):
        raise UnsafeOutput(f"{path}: is not {what} that scemos made, so it is not removed; move it away, "
                           f"or {PICK_ANOTHER}")
    shutil.rmtree(path)


def only_names(folder: os.PathLike | str, patterns: Iterable[str]) -> bool:
    """True when every entry of `folder` (recursively) matches one of the glob `patterns` (relative paths)."""
    folder = os.fspath(folder)
    patterns = list(patterns)
    for dirpath, dirnames, filenames in os.walk(folder):
        for name in dirnames + filenames:
            rel = os.path.relpath(os.path.join(dirpath, name), folder)
            if not any(fnmatch.fnmatchcase(rel, p) for p in patterns):
                return False
    return True


def free_name(path: os.PathLike | str) -> pathlib.Path:
    """`path` when nothing is there, else the first free `path-2`, `path-3`, ...: where to move
    something aside without replacing an earlier copy."""
    path = pathlib.Path(path)
    candidate, k = path, 2
    while os.path.lexists(candidate):
        candidate = path.with_name(f"{path.name}-{k}")
        k += 1
    return candidate


# ------------------------------------------------------------------------------------ locks

_HELD: dict[str, list] = {}          # lock file (real path) -> [fd, depth]
_HELD_GUARD = threading.Lock()


def _holder(fd: int) -> str:
    try:
        text = os.pread(fd, 512, 0).decode("utf-8", "replace")
        info = json.loads(text)
        pid, host, cmd = int(info["pid"]), str(info.get("host", "")), str(info.get("command", ""))
    except (OSError, ValueError, KeyError, TypeError):
        return "another process (pid unknown)"
    here = socket.gethostname()
    return f"pid {pid}" + (f" on {host}" if host and host != here else "") + (f" ({cmd})" if cmd else "")


def _command() -> str:
    argv = [os.path.basename(sys.argv[0] or "python")] + sys.argv[1:]
    text = " ".join(argv)
    return text if len(text) <= 160 else text[:157] + "..."


@contextlib.contextmanager
def _hold(lock_file: str, folder: str) -> Iterator[None]:
    import fcntl

    key = real(lock_file)
    with _HELD_GUARD:
        if key in _HELD:
            _HELD[key][1] += 1
            reentered = True
        else:
            reentered = False
    if reentered:
        try:
            yield
        finally:
            with _HELD_GUARD:
                _HELD[key][1] -= 1
        return
    while True:
        try:
            fd = os.open(key, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise ScemosError(f"{folder}: cannot create its lock file {key} ({exc.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise FolderInUse(f"{folder} is in use by {holder}: one writer at a time; wait for it to finish or "
                              "stop it (a killed process frees the folder), or use another folder") from None
        except OSError as exc:
            if exc.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
                os.close(fd)
                raise
            os.close(fd)  # a file system without flock: go on unlocked rather than refuse to work
            print(f"scemos: warning: {folder}: the file system does not support locks; another process "
                  "writing here at the same time would not be noticed", file=sys.stderr)
            yield
            return
        # The holder before us may have removed the file after we opened it: lock the file that is there.
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(key))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        info = json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "command": _command()})
        os.ftruncate(fd, 0)
        os.pwrite(fd, (info + "\n").encode(), 0)
    except OSError:
        pass  # the lock holds without the note; a second process then reports "pid unknown"
    with _HELD_GUARD:
        _HELD[key] = [fd, 1]
    try:
        yield
    finally:
        with _HELD_GUARD:
            del _HELD[key]
        with contextlib.suppress(OSError):
            os.unlink(key)  # while still locked: a process waiting on this file retries on the new one
        os.close(fd)


def folder_lock(folder: os.PathLike | str) -> contextlib.AbstractContextManager:
    """`with folder_lock(W):` one writer in W at a time (lock file W/.scemos-lock; W is created)."""
    folder = os.path.abspath(os.fspath(folder))
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise ScemosError(f"{folder}: is a file, not a folder")
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as exc:
        raise ScemosError(f"{folder}: cannot create the folder ({exc.strerror})") from None
    return _hold(os.path.join(folder, LOCK_NAME), folder)


def target_lock(path: os.PathLike | str) -> contextlib.AbstractContextManager:
    """One writer of a folder that is replaced as a whole (a dataset): the lock file is its sibling
    `.NAME.scemos-lock`, so it survives the swap. The parent folder is created."""
    path = os.path.abspath(os.fspath(path))
    parent, name = os.path.split(path)
    try:
        os.makedirs(parent, exist_ok=True)
    except OSError as exc:
        raise ScemosError(f"{parent}: cannot create the folder ({exc.strerror})") from None
    return _hold(os.path.join(parent, f".{name}{LOCK_SUFFIX}"), path)
