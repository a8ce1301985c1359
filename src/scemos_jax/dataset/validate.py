"""Check a dataset folder against docs/dataset_format.md and report every problem, naming the file.

`validate_dataset(path)` never raises for a broken dataset: it collects a `Problem` per defect
(structure, format marker and version, array shapes and dtypes, truncated arrays, finite values,
annotation frame ranges, split coverage, scene references, mesh arrays) and keeps going.
`require_valid_dataset(path)` is the same check as an up-front gate for the commands that read a
dataset (prepare, train, pipeline): it raises one DataError naming the first problem.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import zipfile
from collections import Counter
from typing import Any, Optional

import numpy as np
from tqdm import tqdm

from scemos_jax.dataset.types import ACTIONS, FORMAT_NAME, FORMAT_VERSION, MIN_SEQUENCE_FRAMES, SPLITS
from scemos_jax.errors import DataError
from scemos_jax.skeleton import NUM_JOINTS

# Scan joints for NaN/inf in blocks of this many frames (bounded memory on huge datasets).
_SCAN_ROWS = 1 << 16


@dataclasses.dataclass(frozen=True)
class Problem:
    """One defect: the file it is in (an absolute path) and what is wrong."""

    path: str
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


class _Checker:
    def __init__(self, root: str, progress: bool):
        self.root = os.path.abspath(os.fspath(root))
        self.progress = progress
        self.problems: list[Problem] = []

    def p(self, rel: str, message: str) -> None:
        self.problems.append(Problem(os.path.join(self.root, rel), message))

    def json(self, rel: str) -> Any:
        path = os.path.join(self.root, rel)
        if not os.path.isfile(path):
            self.p(rel, "file is missing")
            return None
        try:
            with open(path, encoding="utf-8") as f:
                return json.load(f)
        except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
            self.p(rel, f"not valid JSON ({type(exc).__name__}: {exc})")
            return None

    # -- arrays ---------------------------------------------------------------------------------
    def npy(self, rel: str, dtype: str, row_shape: tuple, rows: Optional[int]) -> Optional[np.ndarray]:
        """Check a .npy file's header, size (truncation), dtype and shape; return a memmap or None."""
        path = os.path.join(self.root, rel)
        if not os.path.isfile(path):
            self.p(rel, "file is missing")
            return None
        try:
            with open(path, "rb") as f:
                version = np.lib.format.read_magic(f)
                reader = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
                shape, fortran, file_dtype = reader(f)
                data_start = f.tell()
        except (ValueError, OSError, SyntaxError) as exc:
            self.p(rel, f"not a readable .npy file ({exc})")
            return None
        need = data_start + int(np.prod(shape, dtype=np.int64)) * file_dtype.itemsize
        size = os.path.getsize(path)
        ok = True
        if size < need:
            self.p(rel, f"truncated: {size} bytes, its header (shape {shape}, {file_dtype}) needs {need}")
            ok = False
        elif size > need:
            self.p(rel, f"{size - need} unexpected trailing bytes after the array data")
        if fortran:
            self.p(rel, "array is in Fortran order; C order is required")
            ok = False
        if np.lib.format.dtype_to_descr(file_dtype) != dtype:
            self.p(rel, f"dtype is {np.lib.format.dtype_to_descr(file_dtype)}, expected {dtype}")
            ok = False
        if tuple(shape[1:]) != tuple(row_shape) or len(shape) != 1 + len(row_shape):
            self.p(rel, f"shape is {shape}, expected (N, {', '.join(map(str, row_shape))})".replace(", )", ")"))
            ok = False
        if rows is not None and len(shape) >= 1 and shape[0] != rows:
            self.p(rel, f"has {shape[0]} rows, dataset.json says num_frames = {rows}")
        if not ok:
            return None
        return np.memmap(path, dtype=file_dtype, mode="r", offset=data_start, shape=tuple(shape))

    def mesh(self, rel: str, object_ids: Optional[set]) -> None:
        path = os.path.join(self.root, rel)
        if not os.path.isfile(path):
            self.p(rel, "file is missing")
            return
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except (ValueError, OSError, EOFError, zipfile.BadZipFile, KeyError) as exc:
            self.p(rel, f"not a readable .npz file ({exc})")
            return
        missing = [k for k in ("vertices", "faces", "face_instance") if k not in arrays]
        if missing:
            self.p(rel, f"missing arrays: {', '.join(missing)}")
            return
        v, f, fi = arrays["vertices"], arrays["faces"], arrays["face_instance"]
        if v.dtype != np.float32 or v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
            self.p(rel, f"vertices must be float32 (V, 3) with V > 0, got {v.dtype} {v.shape}")
            return
        if not np.isfinite(v).all():
            self.p(rel, f"vertices contain NaN or inf ({int((~np.isfinite(v)).any(axis=1).sum())} vertices)")
        if f.dtype != np.int32 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
            self.p(rel, f"faces must be int32 (F, 3) with F > 0, got {f.dtype} {f.shape}")
            return
        bad = (f < 0) | (f >= len(v))
        if bad.any():
            self.p(rel, f"{int(bad.any(axis=1).sum())} faces have vertex indices outside [0, {len(v)}) "
                        f"(first: face {int(np.argmax(bad.any(axis=1)))})")
        if fi.dtype != np.int32 or fi.shape != (len(f),):
            self.p(rel, f"face_instance must be int32 of shape ({len(f)},) (one per face), got {fi.dtype} {fi.shape}")
            return
        if object_ids is not None:
            used = set(np.unique(fi).tolist())
            unknown = sorted(used - object_ids - {-1})
            if unknown:
                self.p(rel, f"face_instance names instance ids that scene.json does not list: {unknown[:10]}")
            faceless = sorted(object_ids - used)
            if faceless:
                self.p(rel, f"objects {faceless[:10]} of scene.json have no faces")

    # -- dataset.json ---------------------------------------------------------------------------
    def dataset_meta(self) -> tuple[Optional[dict], dict[str, str]]:
        """Check dataset.json; return it (or None) and scene id -> split."""
        rel = "dataset.json"
        meta = self.json(rel)
        if meta is None:
            return None, {}
        if not isinstance(meta, dict):
            self.p(rel, "must be a JSON object")
            return None, {}
        if meta.get("format") != FORMAT_NAME:
            self.p(rel, f"format marker is {meta.get('format')!r}, expected {FORMAT_NAME!r}")
        version = meta.get("version")
        if not _is_int(version) or not 1 <= version <= FORMAT_VERSION:
            self.p(rel, f"unsupported format version {version!r}; this scemos reads versions 1..{FORMAT_VERSION}")
        for key, want in (("skeleton", "smpl22"), ("units", "m"), ("up", "y")):
            if meta.get(key) != want:
                self.p(rel, f"{key!r} is {meta.get(key)!r}, expected {want!r}")
        for key in ("name", "source"):
            if not isinstance(meta.get(key), str):
                self.p(rel, f"{key!r} must be a string")
        for key in ("num_scenes", "num_sequences", "num_frames"):
            if not _is_int(meta.get(key)) or meta.get(key) < 0:
                self.p(rel, f"{key!r} must be a non-negative integer, got {meta.get(key)!r}")
        if not isinstance(meta.get("info", {}), dict):
            self.p(rel, "'info' must be an object")
        extras = meta.get("extras", {})
        if not isinstance(extras, dict) or not all(
                isinstance(s, dict) and isinstance(s.get("dtype"), str) and isinstance(s.get("shape"), list)
                and all(_is_int(d) and d >= 0 for d in s["shape"]) for s in extras.values()):
            self.p(rel, "'extras' must map names to {\"dtype\": str, \"shape\": [int, ...]}")
            meta["extras"] = {}
        split_of: dict[str, str] = {}
        splits = meta.get("splits")
        if not isinstance(splits, dict):
            self.p(rel, "'splits' is missing or not an object mapping split names to scene ids")
            return meta, {}
        if not splits:
            self.p(rel, "'splits' is empty: a dataset needs at least one split")
        order = sorted(splits, key=lambda k: (SPLITS.index(k) if k in SPLITS else len(SPLITS), str(k)))
        for name in order:
            ids = splits[name]
            if name not in SPLITS:
                self.p(rel, f"unknown split {name!r}; splits are {', '.join(SPLITS)}")
            if not isinstance(ids, list) or not all(isinstance(s, str) for s in ids):
                self.p(rel, f"split {name!r} must be a list of scene ids")
                continue
            if not ids:
                self.p(rel, f"split {name!r} is empty")
            for s in ids:
                if s in split_of:
                    self.p(rel, f"scene {s!r} is listed in split {split_of[s]!r} and again in {name!r}")
                else:
                    split_of[s] = name
        if _is_int(meta.get("num_scenes")) and meta["num_scenes"] != len(split_of):
            self.p(rel, f"num_scenes = {meta['num_scenes']} but the splits list {len(split_of)} scenes")
        return meta, split_of

    # -- scenes ---------------------------------------------------------------------------------
    def scenes(self, split_of: dict[str, str]) -> dict[str, Optional[set]]:
        """Check every scene folder; return scene id -> object instance ids (None if unknown)."""
        folder = os.path.join(self.root, "scenes")
        present = sorted(d for d in os.listdir(folder) if os.path.isdir(os.path.join(folder, d))) \
            if os.path.isdir(folder) else []
        if not os.path.isdir(folder):
            self.p("scenes", "folder is missing")
        for d in present:
            if d not in split_of:
                self.p(f"scenes/{d}", "scene folder is not listed in any split of dataset.json")
        objects: dict[str, Optional[set]] = {}
        for scene_id in sorted(split_of):
            rel = f"scenes/{scene_id}"
            if scene_id not in present:
                self.p(rel, f"scene listed in split {split_of[scene_id]!r} of dataset.json is missing")
                continue
            objects[scene_id] = self.scene_json(f"{rel}/scene.json", scene_id, split_of[scene_id])
            self.mesh(f"{rel}/mesh.npz", objects[scene_id])
        return objects

    def scene_json(self, rel: str, scene_id: str, split: str) -> Optional[set]:
        meta = self.json(rel)
        if meta is None:
            return None
        if not isinstance(meta, dict):
            self.p(rel, "must be a JSON object")
            return None
        if meta.get("id") != scene_id:
            self.p(rel, f"id is {meta.get('id')!r}, but the folder is {scene_id!r}")
        if meta.get("split") != split:
            self.p(rel, f"split is {meta.get('split')!r}, but dataset.json puts the scene in {split!r}")
        if not isinstance(meta.get("room", {}), dict):
            self.p(rel, "'room' must be an object")
        objs = meta.get("objects")
        if not isinstance(objs, list):
            self.p(rel, "'objects' must be a list")
            return None
        ids: set = set()
        for i, o in enumerate(objs):
            at = f"object {i}"
            if not isinstance(o, dict):
                self.p(rel, f"{at} is not an object")
                continue
            iid = o.get("instance_id")
            if not _is_int(iid) or iid < 0:
                self.p(rel, f"{at}: instance_id must be an integer >= 0, got {iid!r}")
            elif iid in ids:
                self.p(rel, f"{at}: instance_id {iid} is used twice")
            else:
                ids.add(iid)
            if not isinstance(o.get("label"), str) or not o.get("label"):
                self.p(rel, f"{at}: 'label' must be a non-empty string")
            if not isinstance(o.get("name"), str):
                self.p(rel, f"{at}: 'name' must be a string")
            col = o.get("color")
            if not (isinstance(col, list) and len(col) == 3 and all(_is_number(c) and 0 <= c <= 1 for c in col)):
                self.p(rel, f"{at}: 'color' must be 3 numbers in [0, 1], got {col!r}")
            lo, hi = o.get("bbox_min"), o.get("bbox_max")
            if not (isinstance(lo, list) and isinstance(hi, list) and len(lo) == 3 and len(hi) == 3
                    and all(_is_number(c) for c in lo + hi) and all(a <= b for a, b in zip(lo, hi))):
                self.p(rel, f"{at}: bbox_min/bbox_max must be 3 finite numbers each with min <= max")
            if not isinstance(o.get("affordances", {}), dict):
                self.p(rel, f"{at}: 'affordances' must be an object")
        return ids

    # -- sequences ------------------------------------------------------------------------------
    def sequences(self, meta: Optional[dict], split_of: dict[str, str], objects: dict[str, Optional[set]]):
        rel = "motions/sequences.json"
        records = self.json(rel)
        num_frames = meta.get("num_frames") if meta and _is_int(meta.get("num_frames")) else None
        joints = self.npy("motions/joints.npy", "<f4", (NUM_JOINTS, 3), num_frames)
        rows = joints.shape[0] if joints is not None else num_frames
        extras = {}
        declared = (meta or {}).get("extras") or {}
        for name, spec in sorted(declared.items()):
            extras[name] = self.npy(f"motions/extra/{name}.npy", spec["dtype"], tuple(spec["shape"]), rows)
        extra_dir = os.path.join(self.root, "motions", "extra")
        if os.path.isdir(extra_dir):
            for fname in sorted(os.listdir(extra_dir)):
                if not fname.endswith(".npy") or fname[:-4] not in declared:
                    self.p(f"motions/extra/{fname}", "file is not declared in the 'extras' of dataset.json")
        if records is None:
            return
        if not isinstance(records, list):
            self.p(rel, "must be a JSON list of sequence records")
            return
        if meta and _is_int(meta.get("num_sequences")) and meta["num_sequences"] != len(records):
            self.p("dataset.json", f"num_sequences = {meta['num_sequences']} but {rel} has {len(records)}")
        seen: set = set()
        spans = []
        it = tqdm(records, desc="check sequences", unit="seq", disable=not self.progress, leave=False)
        for i, r in enumerate(it):
            if not isinstance(r, dict):
                self.p(rel, f"record {i} is not an object")
                continue
            sid = r.get("id")
            at = f"sequence {sid!r}" if isinstance(sid, str) else f"record {i}"
            if not isinstance(sid, str) or not sid:
                self.p(rel, f"record {i}: 'id' must be a non-empty string")
            elif sid in seen:
                self.p(rel, f"{at}: id used twice")
            seen.add(sid)
            scene = r.get("scene_id")
            if scene not in split_of:
                self.p(rel, f"{at}: scene {scene!r} is not in any split of dataset.json")
            elif scene not in objects:
                self.p(rel, f"{at}: scene {scene!r} has no scene folder")
            fps = r.get("fps")
            if not _is_number(fps) or fps <= 0:
                self.p(rel, f"{at}: fps must be a positive number, got {fps!r}")
            off, n = r.get("offset"), r.get("length")
            if not (_is_int(off) and _is_int(n) and off >= 0 and n >= MIN_SEQUENCE_FRAMES):
                self.p(rel, f"{at}: offset/length must be integers >= 0 / >= {MIN_SEQUENCE_FRAMES}, got {off!r}/{n!r}")
                continue
            if rows is not None and off + n > rows:
                self.p(rel, f"{at}: frames {off}..{off + n - 1} lie beyond motions/joints.npy's {rows} rows")
            else:
                spans.append((off, n, at))
            self.annotations(rel, at, r.get("annotations"), n, objects.get(scene))
            if joints is not None and off + n <= rows:
                self.finite(joints, off, n, "motions/joints.npy", at)
                for name, arr in extras.items():
                    if arr is not None and arr.dtype.kind == "f":
                        self.finite(arr, off, n, f"motions/extra/{name}.npy", at)
        spans.sort()
        for (o1, n1, a1), (o2, n2, a2) in zip(spans, spans[1:]):
            if o2 < o1 + n1:
                self.p(rel, f"{a1} and {a2} share rows {o2}..{min(o1 + n1, o2 + n2) - 1} of motions/joints.npy")

    def finite(self, array: np.ndarray, off: int, n: int, rel: str, at: str) -> None:
        first, total = None, 0
        for start in range(off, off + n, _SCAN_ROWS):
            block = np.asarray(array[start:min(start + _SCAN_ROWS, off + n)])
            bad = ~np.isfinite(block.reshape(len(block), -1)).all(axis=1)
            if bad.any() and first is None:
                first = start - off + int(np.argmax(bad))
            total += int(bad.sum())
        if total:
            self.p(rel, f"{at}: NaN or inf values in {total} frames (first: frame {first} of the sequence, "
                        f"row {off + first})")

    def annotations(self, rel: str, at: str, anns: Any, length: int, object_ids: Optional[set]) -> None:
        if not isinstance(anns, list):
            self.p(rel, f"{at}: 'annotations' must be a list")
            return
        for j, a in enumerate(anns):
            aat = f"{at} annotation {j}"
            if not isinstance(a, dict):
                self.p(rel, f"{aat} is not an object")
                continue
            s, e = a.get("start"), a.get("end")
            if not (_is_int(s) and _is_int(e)):
                self.p(rel, f"{aat}: start/end must be integers, got {s!r}/{e!r}")
            elif not 0 <= s < e <= length:
                self.p(rel, f"{aat}: text span [{s}, {e}) is out of range: the sequence has frames [0, {length})")
            if not isinstance(a.get("text"), str) or not a.get("text", "").strip():
                self.p(rel, f"{aat}: 'text' must be a non-empty string")
            if a.get("action") not in ACTIONS:
                self.p(rel, f"{aat}: unknown action {a.get('action')!r}; known: {', '.join(ACTIONS)}")
            t = a.get("target")
            if t is not None and (not _is_int(t) or (object_ids is not None and t not in object_ids)):
                self.p(rel, f"{aat}: target {t!r} is not an object instance id of the sequence's scene")


def validate_dataset(path: str, progress: bool = False) -> list[Problem]:
    """Every problem of the dataset at `path` (empty when it is valid), in a stable order."""
    checker = _Checker(path, progress)
    if not os.path.isdir(checker.root):
        return [Problem(checker.root, "no such dataset folder")]
    meta, split_of = checker.dataset_meta()
    objects = checker.scenes(split_of)
    checker.sequences(meta, split_of, objects)
    return checker.problems


def _stamp(root: str) -> tuple:
    """(path, size, mtime) of every file that defines the dataset (its cache folder excluded)."""
    out = []
    for top in ("dataset.json", "motions", "scenes"):
        path = os.path.join(root, top)
        if os.path.isfile(path):
            out.append((top, os.path.getsize(path), os.stat(path).st_mtime_ns))
        for folder, dirs, files in os.walk(path):
            dirs.sort()
            for name in sorted(files):
                st = os.stat(os.path.join(folder, name))
                out.append((os.path.relpath(os.path.join(folder, name), root), st.st_size, st.st_mtime_ns))
    return tuple(out)


@functools.lru_cache(maxsize=8)
def _problems_of(root: str, model_fps: Optional[float], stamp: tuple) -> tuple[Problem, ...]:
    problems = validate_dataset(root)
    if problems or model_fps is None:
        return tuple(problems)
    from scemos_jax.dataset.reader import open_dataset
    from scemos_jax.motion.resample import model_frame_count

    index = os.path.join(root, "motions", "sequences.json")
    return tuple(Problem(index, f"sequence {s.id!r}: {s.length} frames at {s.fps:g} fps give fewer than "
                              f"{MIN_SEQUENCE_FRAMES} frames at the model rate of {model_fps:g} fps")
                 for s in open_dataset(root).sequences()
                 if model_frame_count(s.length, s.fps, model_fps) < MIN_SEQUENCE_FRAMES)


def require_valid_dataset(path: str, model_fps: Optional[float] = None) -> None:
    """Raise DataError naming the first problem `validate_dataset` finds (and, with `model_fps`, any
    sequence too short to give motion features at that rate). Memoised per the files' sizes and
    modification times, so the stages of one pipeline run check a dataset once."""
    root = os.path.abspath(os.fspath(path))
    if not os.path.isdir(root):
        raise DataError(f"{root}: no such dataset folder")
    problems = _problems_of(root, None if model_fps is None else float(model_fps), _stamp(root))
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise DataError(f"{problems[0]}{more}; `scemos check-data {root}` lists every problem")


def summarize_dataset(ds) -> dict:
    """Counts per split (scenes, sequences, frames, hours) and the actions histogram (count, seconds)."""
    per_split = {}
    for split in list(ds.splits):
        seqs = list(ds.sequences(split))
        per_split[split] = {
            "scenes": len(ds.splits[split]), "sequences": len(seqs), "frames": sum(s.length for s in seqs),
            "hours": sum(s.duration for s in seqs) / 3600.0,
        }
    counts: Counter = Counter()
    seconds: Counter = Counter()
    fps: Counter = Counter()
    for s in ds.sequences():
        fps[s.fps] += 1
        for a in s.annotations:
            counts[a.action] += 1
            seconds[a.action] += (a.end - a.start) / s.fps
    return {"name": ds.name, "source": ds.source, "splits": per_split,
            "actions": {k: {"count": counts[k], "seconds": seconds[k]} for k in sorted(counts)},
            "fps": dict(sorted(fps.items())), "extras": ds.extra_names}
