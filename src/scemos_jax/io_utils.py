"""Atomic file writes: a reader sees the old file or the whole new one, never half a file.

Every helper writes to a temporary sibling (same folder, so the final `os.replace` is a rename
on one file system) and renames it into place only when the write succeeded; on any error the
temporary file is removed and the target is left as it was. Unlike `tempfile.mkstemp` (mode
0600) the temporary file is created with mode 0o666 masked by the process umask, so finished
outputs (datasets, PNGs, reports) have the usual permissions, as if written with `open`.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import threading
from typing import Any, Iterator

import numpy as np

_FILE_MODE = 0o666  # the kernel applies the umask, as `open(path, "w")` does


@contextlib.contextmanager
def atomic_path(path: os.PathLike | str, suffix: str | None = None) -> Iterator[str]:
    """Yield a fresh temporary sibling path of `path`; it replaces `path` when the block succeeds.

    For writers that want a file name (matplotlib, imageio, ffmpeg, zipfile). The temporary file
    already exists (empty) with the usual mode; its name ends with `suffix` (default: the
    extension of `path`), so writers that pick a format by extension see the right one.
    The parent folder is created if needed.
    """
    path = os.path.abspath(os.fspath(path))
    directory, name = os.path.split(path)
    os.makedirs(directory, exist_ok=True)
    if suffix is None:
        suffix = os.path.splitext(name)[1]
    tmp = os.path.join(directory, f".{name}.{os.getpid()}-{secrets.token_hex(4)}.tmp{suffix}")
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, _FILE_MODE))
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_open(path: os.PathLike | str, mode: str = "w", encoding: str | None = "utf-8",
                fsync: bool = True) -> Iterator[Any]:
    """`with atomic_open(path, "w") as f: f.write(...)`: an open file that replaces `path` on success.

    `mode` is "w" (text, `encoding`) or "wb" (binary). With `fsync` the data reach the disk before
    the rename, so a crash cannot leave an empty file under the final name.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open: mode must be 'w' or 'wb', got {mode!r}")
    with atomic_path(path) as tmp:
        with open(tmp, mode, encoding=None if mode == "wb" else encoding) as f:
            yield f
            f.flush()
            if fsync:
                os.fsync(f.fileno())


def atomic_write_text(path: os.PathLike | str, text: str) -> None:
    """Write `text` (UTF-8) to `path` atomically."""
    with atomic_open(path, "w") as f:
        f.write(text)


def atomic_write_bytes(path: os.PathLike | str, data: bytes) -> None:
    """Write `data` to `path` atomically."""
    with atomic_open(path, "wb") as f:
        f.write(data)


def atomic_write_json(path: os.PathLike | str, obj: Any, indent: int | None = 1) -> None:
    """Deterministic JSON (sorted keys, no NaN, trailing newline) written atomically."""
    atomic_write_text(path, json.dumps(obj, indent=indent, sort_keys=True, allow_nan=False) + "\n")


def atomic_save_npz(path: os.PathLike | str, arrays: dict[str, np.ndarray]) -> None:
    """`np.savez` (no pickled objects) written atomically."""
    with atomic_open(path, "wb", fsync=False) as f:
        np.savez(f, allow_pickle=False, **{k: np.asarray(v) for k, v in arrays.items()})


def atomic_save_npy(path: os.PathLike | str, array: np.ndarray) -> None:
    """`np.save` (no pickled objects) written atomically."""
    with atomic_open(path, "wb", fsync=False) as f:
        np.save(f, np.asarray(array), allow_pickle=False)


# CPython 3.11's `ast` is not thread-safe ("AST constructor recursion depth mismatch"), and numpy
# parses every .npy header with `ast.literal_eval`: the input pipeline's reader threads serialise here.
_NPY_HEADER_LOCK = threading.Lock()


def load_npy(path: str, mmap_mode: str | None = None) -> np.ndarray:
    """`np.load` of one .npy file without pickles, safe to call from several threads at once."""
    with _NPY_HEADER_LOCK:
        return np.load(path, mmap_mode=mmap_mode, allow_pickle=False)


def load_npz(path: str) -> dict[str, np.ndarray]:
    """Every array of an .npz (no pickles), read under the same lock as `load_npy`."""
    with _NPY_HEADER_LOCK, np.load(path, allow_pickle=False) as z:
        return {name: z[name] for name in z.files}


def check_writable(folder: os.PathLike | str, subfolders: tuple[str, ...] = ()) -> None:
    """Raise ScemosError (one line, naming the path) unless `folder` and its `subfolders` can take
    new files, before a command does work that it would lose on the first write. Nothing is
    created: a missing folder is judged by the nearest folder above it that exists."""
    from scemos_jax.errors import ScemosError

    def probe(path: str) -> None:
        existing = path
        while not os.path.exists(existing):
            existing = os.path.dirname(existing)
        if not os.path.isdir(existing):
            raise ScemosError(f"{path}: cannot be a folder: {existing} is a file")
        name = os.path.join(existing, f".scemos-write-test-{os.getpid()}-{secrets.token_hex(4)}")
        try:
            os.close(os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL, _FILE_MODE))
            os.unlink(name)
        except OSError as exc:
            raise ScemosError(f"{existing}: not writable ({exc.strerror or exc}); "
                              "fix its permissions or pick another folder") from None

    folder = os.path.abspath(os.fspath(folder))
    probe(folder)
    for sub in subfolders:
        path = os.path.join(folder, sub)
        if os.path.exists(path):
            probe(path)
