"""Read pickled `.npy` files (TRUMANS object poses) without executing anything but array building.

`np.load(..., allow_pickle=True)` runs arbitrary code from the file. `load_pickled_npy` instead
parses the `.npy` header itself and unpickles the payload with `RestrictedUnpickler`, whose
`find_class` admits only what numpy arrays and plain containers need (numpy's array
reconstructors, `ndarray`, `dtype`, numpy scalars, and builtins such as dict/list/str/int/float).
Any other global (e.g. `os.system`, `builtins.eval`, `subprocess.Popen`) is refused with a
`DataError` before it is called, so a malicious file runs nothing.
"""

from __future__ import annotations

import builtins
import collections
import io
import os
import pickle
from typing import Any

import numpy as np

from scemos_jax.errors import DataError


def _numpy_global(module: str, name: str):
    # numpy 2 moved numpy.core to numpy._core; files written by numpy 1 name the old module.
    import importlib

    for candidate in (module, module.replace("numpy.core", "numpy._core"), module.replace("numpy._core", "numpy.core")):
        try:
            return getattr(importlib.import_module(candidate), name)
        except (ImportError, AttributeError):
            continue
    raise DataError(f"numpy has no {module}.{name}")


# (module, name) pairs a pickle may reference. Everything else is refused.
_NUMPY_ALLOWED = {
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"), ("numpy._core.numeric", "_frombuffer"),
    ("numpy", "ndarray"), ("numpy", "dtype"),
}
_BUILTINS_ALLOWED = {"dict", "list", "tuple", "set", "frozenset", "str", "bytes", "bytearray",
                     "int", "float", "complex", "bool"}


class RestrictedUnpickler(pickle.Unpickler):
    """A `pickle.Unpickler` that can build numpy arrays and plain containers, and nothing else."""

    def __init__(self, file, source: str = "<pickle>"):
        super().__init__(file, fix_imports=True, encoding="latin1")
        self.source = source

    def find_class(self, module: str, name: str):
        if (module, name) in _NUMPY_ALLOWED:
            return _numpy_global(module, name)
        if module == "numpy.dtypes" and name.endswith("DType"):
            # numpy >= 1.25 pickles dtypes by their DType class (plain data types only).
            cls = _numpy_global(module, name)
            if isinstance(cls, type) and issubclass(cls, np.dtype):
                return cls
        if module in ("builtins", "__builtin__") and name in _BUILTINS_ALLOWED:
            return getattr(builtins, name)
        if module == "collections" and name == "OrderedDict":
            return collections.OrderedDict
        raise pickle.UnpicklingError(
            f"refuses global {module}.{name}: only numpy arrays, numbers, strings and plain containers are allowed")

    def persistent_load(self, pid):
        raise pickle.UnpicklingError("refuses persistent ids (out-of-band objects)")


def restricted_loads(data: bytes, source: str = "<bytes>") -> Any:
    """Unpickle `data` with `RestrictedUnpickler`; every failure is a `DataError` naming `source`."""
    try:
        return RestrictedUnpickler(io.BytesIO(data), source).load()
    except DataError:
        raise
    except Exception as exc:  # noqa: BLE001 - any unpickling failure is a bad file
        raise DataError(f"{source}: cannot read pickle safely ({type(exc).__name__}: {exc})") from None


def load_pickled_npy(path: str) -> Any:
    """The contents of a `.npy` file that may hold a pickled object array, read safely.

    A 0-d object array (how `np.save` stores a dict) is returned as its item (the dict); any other
    array is returned as an ndarray. Plain (non-object) `.npy` files are read without pickle.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise DataError(f"{path}: file is missing")
    try:
        with open(path, "rb") as f:
            version = np.lib.format.read_magic(f)
            read_header = {(1, 0): np.lib.format.read_array_header_1_0,
                           (2, 0): np.lib.format.read_array_header_2_0}.get(version)
            if read_header is None:
                raise DataError(f"{path}: unsupported .npy version {version}")
            shape, fortran, dtype = read_header(f)
            if not dtype.hasobject:
                f.seek(0)
                return np.load(f, allow_pickle=False)
            payload = f.read()
    except DataError:
        raise
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: not a valid .npy file ({exc})") from None
    array = restricted_loads(payload, path)
    if not isinstance(array, np.ndarray):
        raise DataError(f"{path}: the pickle holds a {type(array).__name__}, expected a numpy array")
    if array.shape != tuple(shape):
        raise DataError(f"{path}: the pickled array has shape {array.shape}, the header says {tuple(shape)}")
    return array.item() if array.ndim == 0 else array
