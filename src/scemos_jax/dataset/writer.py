"""Write a dataset in the on-disk format of docs/dataset_format.md.

The writer streams joints to disk (raw float32 appended to `motions/joints.npy` after a reserved
header that is filled in at close), so a dataset of millions of frames never sits in memory. It
writes into a temporary sibling folder and renames it into place on success; on an exception the
temporary folder is removed. JSON has sorted keys and no timestamps and the `.npz` members have a
fixed date, so the same inputs give a byte-identical dataset.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import shutil
import zipfile
from typing import Any, Optional

import numpy as np

from scemos_jax.dataset.types import (
    ACTIONS, FORMAT_NAME, FORMAT_VERSION, MIN_SEQUENCE_FRAMES, SPLITS, Annotation, SceneMesh, SceneObject,
)
from scemos_jax.errors import DataError, ScemosError
from scemos_jax.folder_safety import check_dataset_target, target_lock
from scemos_jax.skeleton import NUM_JOINTS

# Scene and sequence ids become folder names and JSON keys: keep them portable.
ID_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")

# Every streamed .npy gets a header of exactly this many bytes (a multiple of 64, numpy's alignment).
_NPY_HEADER_BYTES = 128
_NPY_MAGIC = b"\x93NUMPY\x01\x00"
# A fixed member date makes .npz files byte-identical across runs.
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def npy_header(dtype: np.dtype, shape: tuple) -> bytes:
    """A version-1.0 `.npy` header of exactly `_NPY_HEADER_BYTES` bytes for a C-order array."""
    dtype = np.dtype(dtype)
    descr = np.lib.format.dtype_to_descr(dtype)
    text = "{'descr': %r, 'fortran_order': False, 'shape': %r, }" % (descr, tuple(int(s) for s in shape))
    room = _NPY_HEADER_BYTES - len(_NPY_MAGIC) - 2 - 1
    if len(text) > room:
        raise ScemosError(f"array header too long for shape {shape}")
    body = text.ljust(room) + "\n"
    return _NPY_MAGIC + len(body).to_bytes(2, "little") + body.encode("latin1")


class _NpyStream:
    """Appends rows to a `.npy` file whose header is written when the row count is known."""

    def __init__(self, path: str, dtype: np.dtype, row_shape: tuple):
        self.path = path
        self.dtype = np.dtype(dtype).newbyteorder("<") if np.dtype(dtype).byteorder == ">" else np.dtype(dtype)
        self.row_shape = tuple(int(s) for s in row_shape)
        self.rows = 0
        self._file = open(path, "wb")
        self._file.write(b"\0" * _NPY_HEADER_BYTES)

    def append(self, array: np.ndarray) -> None:
        array = np.ascontiguousarray(array, dtype=self.dtype)
        self._file.write(array.tobytes(order="C"))
        self.rows += array.shape[0]

    def close(self) -> None:
        self._file.seek(0)
        self._file.write(npy_header(self.dtype, (self.rows,) + self.row_shape))
        self._file.close()

    def abort(self) -> None:
        if not self._file.closed:
            self._file.close()


def write_npz(path: str, arrays: dict[str, np.ndarray]) -> None:
    """Write an uncompressed-format-compatible `.npz` (deflated members, fixed dates, sorted names)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(arrays):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arrays[name]), allow_pickle=False)
            info = zipfile.ZipInfo(name + ".npy", date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue())


def to_jsonable(value: Any, where: str) -> Any:
    """Plain JSON types from numpy scalars/arrays, tuples and dicts; rejects NaN/inf and odd types."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v, where) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v, where) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist(), where)
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        if not math.isfinite(float(value)):
            raise DataError(f"{where}: non-finite number {value!r} cannot be stored in JSON")
        return float(value)
    if value is None or isinstance(value, str):
        return value
    raise DataError(f"{where}: value of type {type(value).__name__} cannot be stored in JSON")


def write_json(path: str, obj: Any) -> None:
    """Deterministic JSON: sorted keys, fixed separators, trailing newline."""
    with open(path, "w", encoding="utf-8") as f:
        json.dump(obj, f, sort_keys=True, indent=1, ensure_ascii=False, allow_nan=False)
        f.write("\n")


def write_json_lines(path: str, records: list) -> None:
    """A JSON list with one compact record per line: small and diffable for large datasets."""
    with open(path, "w", encoding="utf-8") as f:
        f.write("[\n")
        f.write(",\n".join(json.dumps(r, sort_keys=True, ensure_ascii=False, allow_nan=False) for r in records))
        f.write("\n]\n")


def check_id(kind: str, value: str) -> str:
    if not isinstance(value, str) or not ID_PATTERN.match(value):
        raise DataError(f"{kind} id {value!r} is not valid: use letters, digits, '_', '-', '.' "
                        f"(not starting with '.', '_' or '-')")
    return value


class DatasetWriter:
    """Context manager that writes one dataset (docs/dataset_format.md).

    with DatasetWriter(out_dir, name="demo", source="synthetic", info={...}) as w:
        w.add_scene(scene_id, mesh, objects, split, room=None)
        w.add_sequence(seq_id, scene_id, joints, fps, annotations, extras=None)

    Scenes must be added before the sequences that use them. Nothing appears at `out_dir` unless the
    `with` block finishes without an exception. A new or empty `out_dir` is written; an existing
    dataset is replaced only with `overwrite=True`, only once the new dataset is complete, and only
    when it holds nothing but the dataset's own files (folder_safety.check_dataset_target): a
    folder of anything else is refused, never deleted. While open, the writer holds the lock of
    `out_dir` (folder_safety.target_lock), so a second writer of the same folder is refused.
    """

    def __init__(self, out_dir: str, name: str, source: str, info: Optional[dict] = None,
                 overwrite: bool = False):
        self.out_dir = os.path.abspath(os.fspath(out_dir))
        self.name = str(name)
        self.source = str(source)
        self.info = to_jsonable(dict(info or {}), f"{self.out_dir}: info")
        self.overwrite = overwrite
        self._tmp: Optional[str] = None
        self._scenes: dict[str, dict] = {}        # scene_id -> {"split", "instance_ids"}
        self._sequences: list[dict] = []
        self._seq_ids: set[str] = set()
        self._joints: Optional[_NpyStream] = None
        self._extras: dict[str, _NpyStream] = {}
        self._extras_fixed = False
        self._lock = contextlib.ExitStack()

    # -- lifecycle ------------------------------------------------------------------------------
    def __enter__(self) -> "DatasetWriter":
        check_dataset_target(self.out_dir, self.overwrite)  # before the lock: creates nothing
        self._lock.enter_context(target_lock(self.out_dir))
        try:
            self._open()
        except BaseException:
            self._lock.close()
            raise
        return self

    def _open(self) -> None:
        check_dataset_target(self.out_dir, self.overwrite)  # again, now that no other writer can change it
        parent = os.path.dirname(self.out_dir)
        self._tmp = os.path.join(parent, f".{os.path.basename(self.out_dir)}.tmp-{os.getpid()}")
        if os.path.exists(self._tmp):
            shutil.rmtree(self._tmp)
        os.makedirs(os.path.join(self._tmp, "scenes"))
        os.makedirs(os.path.join(self._tmp, "motions"))
        self._joints = _NpyStream(os.path.join(self._tmp, "motions", "joints.npy"), np.float32, (NUM_JOINTS, 3))

    def __exit__(self, exc_type, exc, tb) -> bool:
        with self._lock:
            if exc_type is None:
                try:
                    self._finish()
                except BaseException:
                    self._abort()
                    raise
            else:
                self._abort()
        return False

    def _abort(self) -> None:
        for stream in [self._joints, *self._extras.values()]:
            if stream is not None:
                stream.abort()
        if self._tmp and os.path.exists(self._tmp):
            shutil.rmtree(self._tmp, ignore_errors=True)

    def _finish(self) -> None:
        if not self._scenes:
            raise DataError(f"{self.out_dir}: a dataset needs at least one scene")
        self._joints.close()
        extras_meta = {}
        for name, stream in self._extras.items():
            stream.close()
            extras_meta[name] = {"dtype": np.lib.format.dtype_to_descr(stream.dtype), "shape": list(stream.row_shape)}
        splits = {s: sorted(k for k, v in self._scenes.items() if v["split"] == s) for s in SPLITS}
        splits = {s: ids for s, ids in splits.items() if ids}
        write_json_lines(os.path.join(self._tmp, "motions", "sequences.json"), self._sequences)
        write_json(os.path.join(self._tmp, "dataset.json"), {
            "format": FORMAT_NAME, "version": FORMAT_VERSION, "name": self.name, "source": self.source,
            "skeleton": "smpl22", "units": "m", "up": "y", "splits": splits,
            "num_scenes": len(self._scenes), "num_sequences": len(self._sequences),
            "num_frames": self._joints.rows, "extras": extras_meta, "info": self.info,
        })
        check_dataset_target(self.out_dir, self.overwrite)  # a file added to it meanwhile is not lost
        if os.path.exists(self.out_dir):
            # Replace an existing dataset only now that the new one is complete.
            old = self._tmp + ".old"
            os.replace(self.out_dir, old)
            os.replace(self._tmp, self.out_dir)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(self._tmp, self.out_dir)
        self._tmp = None

    def _require_open(self) -> None:
        if self._tmp is None:
            raise ScemosError("DatasetWriter is not open: use it as `with DatasetWriter(...) as w:`")

    # -- scenes ---------------------------------------------------------------------------------
    def add_scene(self, scene_id: str, mesh: SceneMesh, objects: list[SceneObject], split: str,
                  room: Optional[dict] = None) -> None:
        """Store a scene's mesh (y up, metres), its objects and its split ("train", "val" or "test")."""
        self._require_open()
        where = f"scene {scene_id!r}"
        check_id("scene", scene_id)
        if scene_id in self._scenes:
            raise DataError(f"{where}: added twice")
        if split not in SPLITS:
            raise DataError(f"{where}: split {split!r} is not one of {', '.join(SPLITS)}")
        vertices = np.asarray(mesh.vertices)
        faces = np.asarray(mesh.faces)
        face_instance = np.asarray(mesh.face_instance)
        if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
            raise DataError(f"{where}: vertices must have shape (V, 3) with V > 0, got {vertices.shape}")
        if not np.all(np.isfinite(vertices)):
            raise DataError(f"{where}: vertices contain NaN or inf")
        if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0 or not np.issubdtype(faces.dtype, np.integer):
            raise DataError(f"{where}: faces must be integers of shape (F, 3) with F > 0, got {faces.dtype} {faces.shape}")
        if faces.min() < 0 or faces.max() >= len(vertices):
            raise DataError(f"{where}: face indices must lie in [0, {len(vertices)}), got [{faces.min()}, {faces.max()}]")
        if face_instance.shape != (len(faces),) or not np.issubdtype(face_instance.dtype, np.integer):
            raise DataError(f"{where}: face_instance must be integers of shape ({len(faces)},), got "
                            f"{face_instance.dtype} {face_instance.shape}")
        ids = [int(o.instance_id) for o in objects]
        if len(set(ids)) != len(ids):
            raise DataError(f"{where}: object instance ids are not unique: {sorted(ids)}")
        if any(i < 0 for i in ids):
            raise DataError(f"{where}: object instance ids must be >= 0 (-1 marks room faces)")
        unknown = sorted(set(np.unique(face_instance).tolist()) - set(ids) - {-1})
        if unknown:
            raise DataError(f"{where}: face_instance names instance ids with no object: {unknown[:10]}")
        faceless = sorted(set(ids) - set(np.unique(face_instance).tolist()))
        if faceless:
            raise DataError(f"{where}: objects {faceless[:10]} have no faces in the mesh")
        for o in objects:
            if len(o.color) != 3 or not all(0.0 <= float(c) <= 1.0 for c in o.color):
                raise DataError(f"{where}: object {o.instance_id} colour {o.color} is not RGB in [0, 1]")
            if len(o.bbox_min) != 3 or len(o.bbox_max) != 3 or any(a > b for a, b in zip(o.bbox_min, o.bbox_max)):
                raise DataError(f"{where}: object {o.instance_id} bbox {o.bbox_min}..{o.bbox_max} is not a box")
        folder = os.path.join(self._tmp, "scenes", scene_id)
        os.makedirs(folder)
        write_npz(os.path.join(folder, "mesh.npz"), {
            "vertices": vertices.astype(np.float32), "faces": faces.astype(np.int32),
            "face_instance": face_instance.astype(np.int32),
        })
        write_json(os.path.join(folder, "scene.json"), {
            "id": scene_id, "split": split,
            "objects": [to_jsonable(o.to_json(), f"{where}: object {o.instance_id}") for o in objects],
            "room": to_jsonable(dict(room or {}), f"{where}: room"),
        })
        self._scenes[scene_id] = {"split": split, "instance_ids": set(ids)}

    def add_scene_file(self, scene_id: str, name: str, arrays: dict[str, np.ndarray]) -> None:
        """Store extra per-scene arrays as `scenes/<scene_id>/<name>.npz` (e.g. TRUMANS occupancy grids)."""
        self._require_open()
        if scene_id not in self._scenes:
            raise DataError(f"{self.out_dir}: add_scene_file for unknown scene {scene_id!r}")
        check_id("scene file", name)
        if name in ("mesh", "scene"):
            raise DataError(f"{self.out_dir}: scene file name {name!r} is reserved")
        write_npz(os.path.join(self._tmp, "scenes", scene_id, f"{name}.npz"), arrays)

    def set_info(self, info: dict) -> None:
        """Replace the dataset's `info` block (written at close), e.g. with statistics gathered while importing."""
        self.info = to_jsonable(dict(info), f"{self.out_dir}: info")

    # -- sequences ------------------------------------------------------------------------------
    def add_sequence(self, seq_id: str, scene_id: str, joints: np.ndarray, fps: float,
                     annotations: list[Annotation], extras: Optional[dict[str, np.ndarray]] = None) -> None:
        """Append one sequence: world joints (T, 22, 3) metres at `fps` frames/s, its annotations
        (frames [start, end) of this sequence) and optional per-frame arrays `extras` (T, ...).

        The first sequence fixes the names, dtypes and trailing shapes of the extras; every later
        sequence must give the same ones.
        """
        self._require_open()
        where = f"sequence {seq_id!r}"
        check_id("sequence", seq_id)
        if seq_id in self._seq_ids:
            raise DataError(f"{where}: added twice")
        if scene_id not in self._scenes:
            raise DataError(f"{where}: unknown scene {scene_id!r} (add the scene first)")
        joints = np.asarray(joints)
        if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3) or joints.shape[0] < MIN_SEQUENCE_FRAMES:
            raise DataError(f"{where}: joints must have shape (T, {NUM_JOINTS}, 3) with T >= {MIN_SEQUENCE_FRAMES}, "
                            f"got {joints.shape}")
        if not np.issubdtype(joints.dtype, np.floating) and not np.issubdtype(joints.dtype, np.integer):
            raise DataError(f"{where}: joints must be numbers, got dtype {joints.dtype}")
        bad = ~np.isfinite(joints).all(axis=(1, 2))
        if bad.any():
            raise DataError(f"{where}: joints contain NaN or inf at frame {int(np.argmax(bad))} "
                            f"({int(bad.sum())} frames in all)")
        if not (isinstance(fps, (int, float, np.number)) and math.isfinite(float(fps)) and float(fps) > 0):
            raise DataError(f"{where}: fps must be a positive number, got {fps!r}")
        length = int(joints.shape[0])
        anns = [self._check_annotation(a, i, length, scene_id, where) for i, a in enumerate(annotations)]
        extras = dict(extras or {})
        self._check_extras(extras, length, where)
        offset = self._joints.rows
        self._joints.append(joints.astype(np.float32))
        for name in sorted(extras):
            self._extras[name].append(np.asarray(extras[name]))
        self._sequences.append({"id": seq_id, "scene_id": scene_id, "fps": float(fps), "offset": offset,
                                "length": length, "annotations": anns})
        self._seq_ids.add(seq_id)

    def _check_annotation(self, a: Annotation, i: int, length: int, scene_id: str, where: str) -> dict:
        at = f"{where}: annotation {i}"
        if not isinstance(a, Annotation):
            raise DataError(f"{at}: expected an Annotation, got {type(a).__name__}")
        if not (0 <= int(a.start) < int(a.end) <= length):
            raise DataError(f"{at}: frames [{a.start}, {a.end}) are not a non-empty range inside [0, {length})")
        if a.action not in ACTIONS:
            raise DataError(f"{at}: unknown action {a.action!r}; known: {', '.join(ACTIONS)}")
        if not isinstance(a.text, str) or not a.text.strip():
            raise DataError(f"{at}: text is empty")
        if a.target is not None and int(a.target) not in self._scenes[scene_id]["instance_ids"]:
            raise DataError(f"{at}: target {a.target} is not an object instance of scene {scene_id!r}")
        return a.to_json()

    def _check_extras(self, extras: dict, length: int, where: str) -> None:
        for name, value in extras.items():
            check_id("extra", name)
            value = np.asarray(value)
            if value.ndim < 1 or value.shape[0] != length:
                raise DataError(f"{where}: extra {name!r} must be per-frame with {length} rows, got shape {value.shape}")
            if value.dtype.kind not in "biuf":
                raise DataError(f"{where}: extra {name!r} has unsupported dtype {value.dtype} (bool, int or float)")
            if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
                raise DataError(f"{where}: extra {name!r} contains NaN or inf")
        if not self._extras_fixed:
            if extras:
                os.makedirs(os.path.join(self._tmp, "motions", "extra"))
            for name in sorted(extras):
                value = np.asarray(extras[name])
                path = os.path.join(self._tmp, "motions", "extra", f"{name}.npy")
                self._extras[name] = _NpyStream(path, value.dtype, value.shape[1:])
            self._extras_fixed = True
            return
        if set(extras) != set(self._extras):
            raise DataError(f"{where}: extras {sorted(extras)} differ from the first sequence's {sorted(self._extras)}")
        for name, value in extras.items():
            value = np.asarray(value)
            stream = self._extras[name]
            if value.shape[1:] != stream.row_shape or value.dtype.kind != stream.dtype.kind:
                raise DataError(f"{where}: extra {name!r} has {value.dtype} {value.shape[1:]} per frame, "
                                f"the first sequence had {stream.dtype} {stream.row_shape}")
