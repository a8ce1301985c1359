"""Scenes of a TRUMANS import: the room mesh with labelled parts plus the movable objects in place.

Static-scene assumption (docs/trumans.md): a sequence's scene is its room (`Scene_mesh/<room>.obj`)
plus every object of `Object_all/Object_pose/<segment>.npy` (for an augmented clip: of
`object_flag`/`object_mat`) placed at its pose in the sequence's **first** frame. Sequences of one
room whose first-frame poses agree (within `pose_tolerance`) share a scene; otherwise each pose
configuration is its own scene `<room>-p<k>`. Placements are column-vector matrices
(world = M @ [v, 1]); `object_mat` rows are converted from the release's row-vector convention.
"""

from __future__ import annotations

import dataclasses
import os
import re
from typing import Optional

import numpy as np
from scipy.spatial.transform import Rotation

from scemos_jax.dataset.types import SceneMesh, SceneObject
from scemos_jax.errors import DataError
from scemos_jax.scene.face_colors import LABEL_COLORS, label_color
from scemos_jax.sources.importers.obj_parts import read_obj_parts
from scemos_jax.sources.importers.restricted_unpickle import load_pickled_npy

# Words that name an object category; room parts named otherwise (floor, wall, ceiling, ...) are room structure.
STRUCTURE_WORDS = {"floor", "wall", "walls", "room", "ceiling", "ground"}
EXTRA_LABELS = {"drawer", "fridge", "refrigerator", "microwave", "oven", "laptop", "keyboard", "mouse",
                "monitor", "computer", "bottle", "cup", "mug", "vase", "book", "phone", "pen", "handbag",
                "bag", "pillow", "basin", "counter", "nightstand", "dresser", "ottoman", "piano", "bathtub"}
KNOWN_LABELS = (set(LABEL_COLORS) | EXTRA_LABELS) - STRUCTURE_WORDS


def words_of(name: str) -> list[str]:
    """Lower-case alphabetic words of an object name: 'Kitchen_Chair.002' -> ['kitchen', 'chair']."""
    spaced = re.sub(r"([a-z])([A-Z])", r"\1 \2", str(name))
    return [w for w in re.split(r"[^a-zA-Z]+", spaced.lower()) if w]


def label_of(name: str, movable: bool) -> Optional[str]:
    """The category of a part or object name: its last known category word ('office_chair' -> chair);
    for movable objects with no known word, the name's last word; None for room structure."""
    words = words_of(name)
    known = [w for w in words if w in KNOWN_LABELS or (w.endswith("s") and w[:-1] in KNOWN_LABELS)]
    if known:
        w = known[-1]
        return w if w in KNOWN_LABELS else w[:-1]
    if movable and words and not set(words) & STRUCTURE_WORDS:
        return words[-1]
    return None


@dataclasses.dataclass
class Room:
    """A room mesh split into its OBJ parts. part_label[p] is None for room structure."""

    name: str
    vertices: np.ndarray          # (V, 3) float64 metres, y up
    faces: np.ndarray             # (F, 3) int64
    face_part: np.ndarray         # (F,) int64 index into part_names
    part_names: list
    part_label: list


def load_room(path: str, name: str) -> Room:
    vertices, faces, names, face_part = read_obj_parts(path)
    labels = [label_of(n, movable=False) for n in names]
    return Room(name, vertices, faces, face_part, names, labels)


def pose_matrices(entry, where: str) -> np.ndarray:
    """(T, 4, 4) object-to-world matrices from one Object_pose entry.

    Accepted entries: {"matrix": (T, 4, 4)} (column vectors: world = M @ [v, 1]) or
    {"location": (T, 3) metres, "rotation": (T, 3) XYZ Euler angles in radians (scipy "xyz")}.
    """
    if not isinstance(entry, dict):
        raise DataError(f"{where}: expected a dict with 'location' and 'rotation' (or 'matrix'), got {type(entry).__name__}")
    try:
        if "matrix" in entry:
            m = np.asarray(entry["matrix"], np.float64)
            if m.ndim != 3 or m.shape[1:] != (4, 4):
                raise DataError(f"{where}: 'matrix' has shape {m.shape}, expected (T, 4, 4)")
            out = m
        else:
            loc = np.asarray(entry["location"], np.float64)
            rot = np.asarray(entry["rotation"], np.float64)
            if loc.ndim != 2 or loc.shape[1] != 3 or rot.shape != loc.shape:
                raise DataError(f"{where}: 'location' {loc.shape} and 'rotation' {rot.shape} must both be (T, 3)")
            out = np.tile(np.eye(4), (len(loc), 1, 1))
            out[:, :3, :3] = Rotation.from_euler("xyz", rot).as_matrix()
            out[:, :3, 3] = loc
    except KeyError as exc:
        raise DataError(f"{where}: missing key {exc}") from None
    except (TypeError, ValueError) as exc:
        raise DataError(f"{where}: not numeric ({exc})") from None
    return out


def read_object_poses(path: str) -> dict:
    """{object name: (T, 4, 4)} from an Object_pose file, read with the restricted unpickler.

    Every problem of the file is collected and raised together. Tracks may be shorter than the
    segment or hold NaN: `placement_at` decides per frame.
    """
    data = load_pickled_npy(path)
    if not isinstance(data, dict):
        raise DataError(f"{path}: expected a pickled dict of object poses, got {type(data).__name__}")
    problems, out = [], {}
    for name in sorted(data, key=str):
        try:
            m = pose_matrices(data[name], f"object {name!r}")
        except DataError as exc:
            problems.append(str(exc))
            continue
        out[str(name)] = m
    if problems:
        raise DataError(f"{path}: " + "; ".join(problems))
    return out


def placement_at(tracks: dict, frame: int) -> tuple[dict, dict]:
    """({name: (4, 4)} poses at segment-local `frame`, {decision: count}).

    An object whose track ends before `frame` (`object_pose_short`) or whose pose there is not
    finite (`object_pose_nan`) is left out of this placement.
    """
    placed, decisions = {}, {}
    for name, m in tracks.items():
        why = "object_pose_short" if frame >= len(m) else None if np.all(np.isfinite(m[frame])) else "object_pose_nan"
        if why:
            decisions[why] = decisions.get(why, 0) + 1
        else:
            placed[name] = m[frame]
    return placed, decisions


def row_to_column(m: np.ndarray) -> np.ndarray:
    """A row-vector object_mat (world = v @ M[:3, :3] + M[:3, 3], as the release's own loader applies
    it) as the column-vector matrix C with world = C @ [v, 1]."""
    out = np.eye(4)
    out[:3, :3] = np.asarray(m, np.float64)[:3, :3].T
    out[:3, 3] = np.asarray(m, np.float64)[:3, 3]
    return out


def object_mat_placement(flag_row: np.ndarray, mat_row: np.ndarray, names: list) -> tuple[dict, dict]:
    """({name: (4, 4)} column-vector poses, {decision: count}) of one timeline row of the object arrays.

    flag_row (K,): for each object of object_list, -1 when absent, else its slot in mat_row (M, 4, 4).
    """
    placed, decisions = {}, {}
    for k, slot in enumerate(np.asarray(flag_row).reshape(-1)):
        if slot < 0:
            continue
        m = mat_row[slot] if slot < len(mat_row) else None
        if m is None or not np.all(np.isfinite(m)):
            decisions["object_mat_invalid"] = decisions.get("object_mat_invalid", 0) + 1
            continue
        placed[str(names[k])] = row_to_column(m)
    return placed, decisions


def same_poses(a: dict, b: dict, tol_m: float, tol_deg: float) -> bool:
    """Whether two {name: (4, 4)} placements hold the same objects within the tolerances."""
    if set(a) != set(b):
        return False
    for k in a:
        if np.linalg.norm(a[k][:3, 3] - b[k][:3, 3]) > tol_m:
            return False
        r = a[k][:3, :3].T @ b[k][:3, :3]
        angle = np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0)))
        if angle > tol_deg:
            return False
    return True


def build_scene(room: Room, placed: dict, object_meshes: dict) -> tuple[SceneMesh, list[SceneObject]]:
    """The scene mesh and objects: labelled room parts (ids first) then placed movable objects (by name).

    placed: {name: (4, 4) pose}; object_meshes: {name: (vertices (V, 3), faces (F, 3))} in object coordinates.
    """
    verts = [room.vertices]
    faces = [room.faces]
    face_instance = np.full(len(room.faces), -1, np.int64)
    objects: list[SceneObject] = []
    next_id = 0
    for p, (name, label) in enumerate(zip(room.part_names, room.part_label)):
        mask = room.face_part == p
        if label is None or not mask.any():
            continue
        face_instance[mask] = next_id
        used = room.vertices[np.unique(room.faces[mask])]
        objects.append(_object(next_id, label, name, used))
        next_id += 1
    instances = [face_instance]
    offset = len(room.vertices)
    for name in sorted(placed):
        v, f = object_meshes[name]
        m = placed[name]
        world = v @ m[:3, :3].T + m[:3, 3]
        verts.append(world)
        faces.append(f + offset)
        instances.append(np.full(len(f), next_id, np.int64))
        objects.append(_object(next_id, label_of(name, movable=True) or "object", name, world))
        offset += len(v)
        next_id += 1
    mesh = SceneMesh(vertices=np.concatenate(verts).astype(np.float32),
                     faces=np.concatenate(faces).astype(np.int32),
                     face_instance=np.concatenate(instances).astype(np.int32))
    return mesh, objects


def _object(instance_id: int, label: str, name: str, points: np.ndarray) -> SceneObject:
    return SceneObject(instance_id=instance_id, label=label, name=" ".join(words_of(name)) or label,
                       color=tuple(float(c) for c in label_color(label)),
                       bbox_min=tuple(float(x) for x in points.min(0)),
                       bbox_max=tuple(float(x) for x in points.max(0)))


def load_object_mesh(path: str) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3), faces (F, 3)) of an object mesh, all parts together."""
    vertices, faces, _, _ = read_obj_parts(path)
    return vertices, faces


def load_occupancy(path: str, shape: tuple) -> Optional[np.ndarray]:
    """The room's occupancy grid as a bool array of `shape`, or None when the file is absent."""
    if not os.path.isfile(path):
        return None
    try:
        grid = np.load(path, mmap_mode="r", allow_pickle=False)
    except (ValueError, OSError) as exc:
        raise DataError(f"{path}: not a plain .npy occupancy grid ({exc})") from None
    if grid.shape != tuple(shape):
        raise DataError(f"{path}: occupancy grid has shape {grid.shape}, expected {tuple(shape)}")
    return np.asarray(grid).astype(bool)
