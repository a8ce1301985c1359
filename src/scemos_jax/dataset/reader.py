"""Read a dataset in the on-disk format of docs/dataset_format.md.

Opening is lazy: it reads the two JSON indexes and memory-maps `motions/joints.npy`; scenes are
loaded on first use and cached. For a full check of a dataset use `validate_dataset`.
"""

from __future__ import annotations

import functools
import json
import os
import zipfile
from typing import Any, Iterator, Optional

import numpy as np

from scemos_jax.dataset.types import FORMAT_NAME, FORMAT_VERSION, SPLITS, Annotation, SceneMesh, SceneObject
from scemos_jax.errors import DataError
from scemos_jax.io_utils import load_npy, load_npz
from scemos_jax.skeleton import NUM_JOINTS

# Faces of the room structure (floor, walls) get this colour in `Scene.mesh`.
ROOM_GREY = (0.72, 0.72, 0.70)


def read_json(path: str) -> Any:
    """Parse a JSON file, turning a missing or malformed file into a DataError that names it."""
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except FileNotFoundError:
        raise DataError(f"{path}: file is missing") from None
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:  # RecursionError: nested too deep
        raise DataError(f"{path}: not valid JSON ({type(exc).__name__}: {exc})") from None


def check_format(meta: Any, path: str) -> None:
    """Raise DataError unless `meta` (dataset.json) carries our format marker and a readable version."""
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        raise DataError(f"{path}: not a scemos dataset (\"format\" must be {FORMAT_NAME!r})")
    version = meta.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or not 1 <= version <= FORMAT_VERSION:
        raise DataError(f"{path}: unsupported format version {version!r}; this scemos reads versions 1..{FORMAT_VERSION}")


def load_npy_mmap(path: str, row_shape: Optional[tuple] = None, rows: Optional[int] = None) -> np.ndarray:
    """Memory-map a `.npy` file read-only, with clear errors for a missing or truncated file."""
    if not os.path.isfile(path):
        raise DataError(f"{path}: file is missing")
    try:
        array = load_npy(path, mmap_mode="r")
    except (ValueError, OSError) as exc:
        raise DataError(f"{path}: unreadable or truncated array ({exc})") from None
    if row_shape is not None and tuple(array.shape[1:]) != tuple(row_shape):
        raise DataError(f"{path}: rows have shape {array.shape[1:]}, expected {tuple(row_shape)}")
    if rows is not None and array.shape[0] != rows:
        raise DataError(f"{path}: has {array.shape[0]} rows, dataset.json says num_frames = {rows}")
    return array


class Sequence:
    """One motion sequence: world joints at the capture rate and its text annotations."""

    def __init__(self, dataset: "Dataset", record: dict):
        self._dataset = dataset
        self.id: str = record["id"]
        self.scene_id: str = record["scene_id"]
        self.fps: float = float(record["fps"])
        self.offset: int = int(record["offset"])
        self.length: int = int(record["length"])
        self.annotations: list[Annotation] = [Annotation.from_json(a) for a in record.get("annotations", [])]

    @property
    def split(self) -> str:
        return self._dataset.split_of(self.scene_id)

    @property
    def joints(self) -> np.ndarray:
        """(T, 22, 3) float32 world joints in metres (a read-only memory-mapped view)."""
        return self._dataset._joints[self.offset:self.offset + self.length]

    @property
    def duration(self) -> float:
        """Seconds."""
        return self.length / self.fps

    def extra(self, name: str) -> np.ndarray:
        """(T, ...) per-frame array `motions/extra/<name>.npy` for this sequence (memory-mapped)."""
        return self._dataset._extra(name)[self.offset:self.offset + self.length]

    def __len__(self) -> int:
        return self.length

    def __repr__(self) -> str:
        return f"Sequence({self.id!r}, scene={self.scene_id!r}, frames={self.length}, fps={self.fps:g})"


class Scene:
    """A scene: its objects, room description and mesh (loaded from scenes/<id>/ on first use)."""

    def __init__(self, root: str, scene_id: str, split: str):
        self.id = scene_id
        self.split = split
        self.folder = os.path.join(root, "scenes", scene_id)
        meta_path = os.path.join(self.folder, "scene.json")
        meta = read_json(meta_path)
        try:
            self.objects: list[SceneObject] = [SceneObject.from_json(o) for o in meta["objects"]]
            self.room: dict = dict(meta.get("room") or {})
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"{meta_path}: malformed scene description ({exc!r})") from None
        self._by_id = {o.instance_id: o for o in self.objects}

    def object(self, instance_id: int) -> SceneObject:
        try:
            return self._by_id[int(instance_id)]
        except KeyError:
            raise DataError(f"{self.folder}: scene {self.id!r} has no object with instance id {instance_id}") from None

    @functools.cached_property
    def raw(self) -> SceneMesh:
        """The stored arrays: vertices (V, 3) float32 m, faces (F, 3) int32, face_instance (F,) int32."""
        path = os.path.join(self.folder, "mesh.npz")
        if not os.path.isfile(path):
            raise DataError(f"{path}: file is missing")
        try:
            z = load_npz(path)
            return SceneMesh(vertices=z["vertices"], faces=z["faces"], face_instance=z["face_instance"])
        except (KeyError, ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
            raise DataError(f"{path}: unreadable mesh ({exc})") from None

    @functools.cached_property
    def mesh(self):
        """trimesh.Trimesh (process=False) with face colours from the objects; room faces grey."""
        import trimesh

        raw = self.raw
        colors = np.tile(np.array(ROOM_GREY + (1.0,)), (len(raw.faces), 1))
        for o in self.objects:
            colors[raw.face_instance == o.instance_id, :3] = o.color
        return trimesh.Trimesh(vertices=raw.vertices, faces=raw.faces,
                               face_colors=np.round(colors * 255).astype(np.uint8), process=False)

    def __repr__(self) -> str:
        return f"Scene({self.id!r}, split={self.split!r}, objects={len(self.objects)})"


class Dataset:
    """A dataset opened with `open_dataset`. Sequences are in file order."""

    def __init__(self, root: str):
        self.root = os.path.abspath(os.fspath(root))
        if not os.path.isdir(self.root):
            raise DataError(f"{self.root}: no such dataset folder")
        meta_path = os.path.join(self.root, "dataset.json")
        meta = read_json(meta_path)
        check_format(meta, meta_path)
        self.meta: dict = meta
        self.info: dict = dict(meta.get("info") or {})
        self.name: str = str(meta.get("name", os.path.basename(self.root)))
        self.source: str = str(meta.get("source", "unknown"))
        splits = meta.get("splits")
        if not isinstance(splits, dict):
            raise DataError(f"{meta_path}: \"splits\" must map split names to lists of scene ids")
        # Standard split order (train, val, test) first, whatever the JSON key order.
        order = sorted(splits, key=lambda k: (SPLITS.index(k) if k in SPLITS else len(SPLITS), str(k)))
        self.splits: dict[str, list[str]] = {str(k): [str(s) for s in splits[k]] for k in order}
        self._split_of = {s: k for k, ids in self.splits.items() for s in ids}
        seq_path = os.path.join(self.root, "motions", "sequences.json")
        records = read_json(seq_path)
        try:
            self._sequences = [Sequence(self, r) for r in records]
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"{seq_path}: malformed sequence record ({exc!r})") from None
        self._by_id = {s.id: s for s in self._sequences}
        self._joints = load_npy_mmap(os.path.join(self.root, "motions", "joints.npy"), (NUM_JOINTS, 3),
                                     int(meta.get("num_frames", -1)) if "num_frames" in meta else None)
        self._extras: dict[str, np.ndarray] = {}
        self._scenes: dict[str, Scene] = {}

    # -- scenes ---------------------------------------------------------------------------------
    def scene_ids(self, split: Optional[str] = None) -> list[str]:
        if split is None:
            return [s for ids in self.splits.values() for s in ids]
        self._check_split(split)
        return list(self.splits.get(split, []))

    def split_of(self, scene_id: str) -> str:
        try:
            return self._split_of[scene_id]
        except KeyError:
            raise DataError(f"{self.root}: scene {scene_id!r} is in no split") from None

    def scene(self, scene_id: str) -> Scene:
        """The scene (cached)."""
        if scene_id not in self._scenes:
            self._scenes[scene_id] = Scene(self.root, scene_id, self.split_of(scene_id))
        return self._scenes[scene_id]

    # -- sequences ------------------------------------------------------------------------------
    def sequences(self, split: Optional[str] = None) -> Iterator[Sequence]:
        if split is not None:
            self._check_split(split)
        for s in self._sequences:
            if split is None or self._split_of.get(s.scene_id) == split:
                yield s

    def sequence(self, seq_id: str) -> Sequence:
        try:
            return self._by_id[seq_id]
        except KeyError:
            raise DataError(f"{self.root}: no sequence {seq_id!r}") from None

    def sequence_ids(self, split: Optional[str] = None) -> list[str]:
        return [s.id for s in self.sequences(split)]

    @property
    def num_frames(self) -> int:
        return int(self._joints.shape[0])

    @property
    def extra_names(self) -> list[str]:
        return sorted((self.meta.get("extras") or {}).keys())

    def _extra(self, name: str) -> np.ndarray:
        if name not in self._extras:
            spec = (self.meta.get("extras") or {}).get(name)
            path = os.path.join(self.root, "motions", "extra", f"{name}.npy")
            if spec is None:
                raise DataError(f"{self.root}: no extra array {name!r} (known: {', '.join(self.extra_names) or 'none'})")
            self._extras[name] = load_npy_mmap(path, tuple(spec["shape"]), self.num_frames)
        return self._extras[name]

    def _check_split(self, split: str) -> None:
        # A standard split name that this dataset leaves empty is fine; a misspelt one is not.
        if split not in self.splits and split not in SPLITS:
            raise DataError(f"{self.root}: no split {split!r} (has {', '.join(self.splits)})")

    def __len__(self) -> int:
        return len(self._sequences)

    def __repr__(self) -> str:
        return f"Dataset({self.root!r}, scenes={len(self._split_of)}, sequences={len(self)}, frames={self.num_frames})"


def open_dataset(path: str) -> Dataset:
    """Open a dataset folder lazily (JSON indexes + a memory map; scenes load on first use)."""
    return Dataset(path)
