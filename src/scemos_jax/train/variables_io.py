"""Model variables as safetensors bytes: the format of exported weights (`scemos export-weights`)
and of the trained weights a run can start from (`config.init_from`, train/finetune.py).

Keys are the nested variable names joined by "/" ("params/encoder/Conv_0/kernel",
"codebook/quantizer/codebook"); floating leaves are stored in a chosen dtype and read back as
float32, integer and bool leaves as they are.
"""

from __future__ import annotations

import numpy as np
from flax import traverse_util

from scemos_jax.errors import DataError, ScemosError

# safetensors dtype names -> numpy (bfloat16 through ml_dtypes, which jax depends on)
_FROM_SAFETENSORS = {"F16": "float16", "BF16": "bfloat16", "F32": "float32", "F64": "float64",
                     "I8": "int8", "I16": "int16", "I32": "int32", "I64": "int64", "U8": "uint8",
                     "U16": "uint16", "U32": "uint32", "U64": "uint64", "BOOL": "bool"}


def _np_dtype(name: str):
    if name == "bfloat16":
        import ml_dtypes

        return np.dtype(ml_dtypes.bfloat16)
    return np.dtype(name)


def flatten(tree, prefix: str = "") -> dict[str, np.ndarray]:
    """{"a/b/c": array} of a nested dict of arrays."""
    out = {}
    for key, value in tree.items():
        key = str(key)
        if "/" in key:
            raise ScemosError(f"variable name {prefix + key!r} holds '/', the key separator of exported weights")
        if isinstance(value, dict) or hasattr(value, "items"):
            out.update(flatten(value, f"{prefix}{key}/"))
        else:
            out[prefix + key] = np.asarray(value)
    return out


def encode_variables(variables, dtype: str) -> bytes:
    """safetensors bytes of `variables`, floating leaves cast to `dtype` (integer and bool kept)."""
    from safetensors.numpy import save

    target = _np_dtype(dtype)
    # np.array, not np.ascontiguousarray: that one turns a scalar (a learned temperature) into shape (1,)
    flat = {k: np.array(v.astype(target) if np.issubdtype(v.dtype, np.floating) else v, order="C")
            for k, v in flatten(variables).items()}
    return save(flat)


def decode_variables(data: bytes, path) -> dict:
    """The nested variables of safetensors bytes, floats back to float32 (`path` names errors)."""
    import safetensors

    try:
        items = safetensors.deserialize(data)
    except Exception as exc:  # safetensors raises its own error types
        raise DataError(f"{path}: cannot read safetensors ({exc})") from None
    flat = {}
    for key, spec in items:
        if spec["dtype"] not in _FROM_SAFETENSORS:
            raise DataError(f"{path}: {key} has dtype {spec['dtype']}, not one exported weights use")
        arr = np.frombuffer(bytes(spec["data"]), _np_dtype(_FROM_SAFETENSORS[spec["dtype"]])).reshape(spec["shape"])
        flat[key] = arr.astype(np.float32) if np.issubdtype(arr.dtype, np.floating) or arr.dtype.name == "bfloat16" \
            else arr.copy()
    return traverse_util.unflatten_dict(flat, sep="/")
