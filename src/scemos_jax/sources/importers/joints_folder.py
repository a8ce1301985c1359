"""Import a folder of your own world joints (docs/import_joints.md) into the dataset format.

Layout:
  SRC/joints/<sequence>.npy   (T, 22, 3) world joints, metres, y up, HumanML3D (= SMPL) joint order
  SRC/scenes/<scene>.<ext>    scene meshes (.obj .ply .glb .gltf .off .stl); or one SRC/scene.<ext> for all
  SRC/annotations.tsv         sequence<TAB>start<TAB>end<TAB>text[<TAB>action], frames [start, end) at the sequence's fps
  SRC/meta.json               optional: {"fps": 20, "sequences": {"<seq>": {"fps": 30, "scene": "<scene>"}},
                                         "scene_splits": {"<scene>": "train" | "val" | "test"}}
A sequence's scene: meta "scene", else scenes/<sequence>.<ext>, else the shared scene.<ext>.
Its fps: meta per-sequence "fps", else meta "fps", else DEFAULT_FPS. Every problem is collected
and raised in one DataError; the dataset is written through DatasetWriter (atomic).
"""

from __future__ import annotations

import json
import math
import os
from typing import Optional

import numpy as np
from tqdm import tqdm

from scemos_jax.dataset.types import ACTIONS, MIN_SEQUENCE_FRAMES, SPLITS, Annotation, SceneMesh
from scemos_jax.dataset.writer import DatasetWriter, ID_PATTERN
from scemos_jax.errors import DataError
from scemos_jax.folder_safety import check_apart, check_dataset_target
from scemos_jax.motion.resample import model_frame_count, resample
from scemos_jax.scene.mesh_io import MESH_SUFFIXES, load_mesh
from scemos_jax.skeleton import NUM_JOINTS
from scemos_jax.sources.importers.action_text import infer_action
from scemos_jax.sources.importers.joint_plausibility import implausible

# HumanML3D's frame rate: the rate assumed when meta.json gives none.
DEFAULT_FPS = 20.0
# Capture rates above this are a typo (or a time base in ms): resampling to them only fills memory.
MAX_FPS = 1000.0


def _find_mesh(folder: str, stem: str) -> Optional[str]:
    for ext in MESH_SUFFIXES:
        path = os.path.join(folder, stem + ext)
        if os.path.isfile(path):
            return path
    return None


def _read_meta(src: str, problems: list) -> dict:
    path = os.path.join(src, "meta.json")
    if not os.path.isfile(path):
        return {}
    try:
        with open(path, encoding="utf-8") as f:
            meta = json.load(f)
    except (OSError, ValueError, RecursionError) as exc:  # ValueError covers bad UTF-8; RecursionError, nesting
        problems.append(f"{path}: not valid JSON ({type(exc).__name__}: {exc})")
        return {}
    if not isinstance(meta, dict):
        problems.append(f"{path}: expected a JSON object")
        return {}
    for key in ("sequences", "scene_splits"):
        if not isinstance(meta.get(key, {}), dict):
            problems.append(f"{path}: {key!r} must be an object")
            meta[key] = {}
    return meta


def _read_annotations(path: str, problems: list) -> dict:
    """{sequence: [(start, end, text, action or None)]} from annotations.tsv."""
    out: dict = {}
    if not os.path.isfile(path):
        return out
    try:
        with open(path, encoding="utf-8") as f:
            lines = f.read().split("\n")
    except UnicodeDecodeError as exc:
        problems.append(f"{path}: not UTF-8 text (byte {exc.start}); save it with UTF-8 encoding")
        return out
    for line_no, line in enumerate(lines, 1):
        line = line.rstrip("\r\n")
        if not line.strip() or line.startswith("#"):
            continue
        fields = line.split("\t")
        if len(fields) not in (4, 5):
            problems.append(f"{path}:{line_no}: expected sequence<TAB>start<TAB>end<TAB>text[<TAB>action]")
            continue
        try:
            start, end = int(fields[1]), int(fields[2])
        except ValueError:
            problems.append(f"{path}:{line_no}: start and end must be integers")
            continue
        action = fields[4].strip() if len(fields) == 5 else None
        if action is not None and action not in ACTIONS:
            problems.append(f"{path}:{line_no}: unknown action {action!r}; known: {', '.join(ACTIONS)}")
            continue
        if not fields[3].strip():
            problems.append(f"{path}:{line_no}: empty text")
            continue
        out.setdefault(fields[0], []).append((start, end, fields[3].strip(), action, line_no))
    return out


def import_joints(src: str, out: str, fps: Optional[float] = None, overwrite: bool = False,
                  progress: bool = True) -> dict:
    """Import the folder `src` into a new dataset `out`; `fps` resamples every sequence to that rate."""
    src = os.path.abspath(os.fspath(src))
    check_apart(out, {"SRC": src})  # --out SRC --overwrite would delete the source
    check_dataset_target(out, overwrite)  # before reading every file, not after
    problems: list[str] = []
    joints_dir = os.path.join(src, "joints")
    if not os.path.isdir(joints_dir):
        raise DataError(f"{joints_dir}: folder is missing (put one (T, 22, 3) .npy per sequence there)")
    if fps is not None and not 0 < fps <= MAX_FPS:
        raise DataError(f"--fps must be a number in (0, {MAX_FPS}], got {fps}")
    meta = _read_meta(src, problems)
    default_fps = meta.get("fps", DEFAULT_FPS)
    names = sorted(f[:-4] for f in os.listdir(joints_dir) if f.endswith(".npy"))
    if not names:
        problems.append(f"{joints_dir}: holds no .npy files")
    annotations = _read_annotations(os.path.join(src, "annotations.tsv"), problems)
    for seq in sorted(set(annotations) - set(names)):
        problems.append(f"{os.path.join(src, 'annotations.tsv')}: sequence {seq!r} has no joints/{seq}.npy")
    shared = _find_mesh(src, "scene")
    sequences, scenes = [], {}
    for name in names:
        path = os.path.join(joints_dir, name + ".npy")
        if not ID_PATTERN.match(name):
            problems.append(f"{path}: the name {name!r} is not a valid id (letters, digits, '_', '-', '.')")
            continue
        try:
            joints = np.load(path, mmap_mode="r", allow_pickle=False)
        except (ValueError, OSError) as exc:
            problems.append(f"{path}: not a plain .npy array ({exc})")
            continue
        if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3) or len(joints) < MIN_SEQUENCE_FRAMES:
            problems.append(f"{path}: shape {joints.shape}, expected (T, {NUM_JOINTS}, 3) with T >= {MIN_SEQUENCE_FRAMES}")
            continue
        bad = ~np.isfinite(np.asarray(joints, np.float64)).all(axis=(1, 2))
        if bad.any():
            problems.append(f"{path}: NaN or inf in {int(bad.sum())} frames (first: {int(np.argmax(bad))})")
            continue
        why = implausible(joints)
        if why:
            problems.append(f"{path}: {why}")
            continue
        entry = meta.get("sequences", {}).get(name, {})
        seq_fps = entry.get("fps", default_fps) if isinstance(entry, dict) else default_fps
        if not (isinstance(seq_fps, (int, float)) and not isinstance(seq_fps, bool) and 0 < seq_fps <= MAX_FPS):
            problems.append(f"{os.path.join(src, 'meta.json')}: fps of {name!r} must be a number in (0, {MAX_FPS}], "
                            f"got {seq_fps!r}")
            continue
        if fps is not None and model_frame_count(len(joints), seq_fps, fps) < MIN_SEQUENCE_FRAMES:
            problems.append(f"{path}: {len(joints)} frames at {seq_fps:g} fps give fewer than {MIN_SEQUENCE_FRAMES} "
                            f"frames at --fps {fps:g}")
            continue
        scene_name = entry.get("scene") if isinstance(entry, dict) else None
        if scene_name is not None:
            mesh = _find_mesh(os.path.join(src, "scenes"), str(scene_name))
            if mesh is None:
                problems.append(f"{os.path.join(src, 'meta.json')}: scene {scene_name!r} of {name!r} has no "
                                f"scenes/{scene_name}.<{'|'.join(e[1:] for e in MESH_SUFFIXES)}>")
                continue
        else:
            mesh = _find_mesh(os.path.join(src, "scenes"), name)
            scene_name = name if mesh else "scene"
            mesh = mesh or shared
            if mesh is None:
                problems.append(f"{path}: no scene mesh: add scenes/{name}.obj (or any mesh format), "
                                f"a shared scene.obj, or a 'scene' in meta.json")
                continue
        if not ID_PATTERN.match(str(scene_name)):
            problems.append(f"{mesh}: scene name {scene_name!r} is not a valid id")
            continue
        length = len(joints)
        anns = []
        for start, end, text, action, line_no in annotations.get(name, []):
            if not 0 <= start < end <= length:
                problems.append(f"{os.path.join(src, 'annotations.tsv')}:{line_no}: frames [{start}, {end}) are "
                                f"not inside sequence {name!r} of {length} frames")
            else:
                anns.append((start, end, text, action))
        scenes[str(scene_name)] = mesh
        sequences.append((name, path, float(seq_fps), str(scene_name), anns))
    splits = meta.get("scene_splits", {})
    for scene, split in splits.items():
        if split not in SPLITS:
            problems.append(f"{os.path.join(src, 'meta.json')}: split {split!r} of scene {scene!r} is not one of {', '.join(SPLITS)}")
    if problems:
        raise DataError(f"{src}: cannot import ({len(problems)} problem{'s' if len(problems) != 1 else ''})"
                        + "".join(f"\n  - {p}" for p in problems))

    frames = 0
    info = {"resampled_to_fps": fps, "default_fps": float(default_fps),
            "src_fps": {name: seq_fps for name, _, seq_fps, _, _ in sequences}}
    with DatasetWriter(out, name=os.path.basename(src), source="joints", info=info, overwrite=overwrite) as w:
        for scene, path in sorted(scenes.items()):
            tm = load_mesh(path)
            w.add_scene(scene, SceneMesh(np.asarray(tm.vertices, np.float32), np.asarray(tm.faces, np.int32),
                                         np.full(len(tm.faces), -1, np.int32)), [], splits.get(scene, "train"),
                        room={"source_mesh": os.path.relpath(path, src)})
        for name, path, seq_fps, scene, anns in tqdm(sequences, desc="import joints", unit="seq", disable=not progress):
            joints = np.asarray(np.load(path, allow_pickle=False), np.float32)
            out_fps = seq_fps
            if fps is not None and fps != seq_fps:
                joints = np.asarray(resample(joints, seq_fps, fps))
                out_fps = float(fps)
            scale = out_fps / seq_fps
            n = len(joints)
            annotations = []
            for start, end, text, action in anns:
                # New frame i (time i / out_fps) lies in the span when start <= i / scale < end.
                a = min(n - 1, math.ceil(start * scale - 1e-9))
                b = min(n, max(a + 1, math.ceil(end * scale - 1e-9)))
                annotations.append(Annotation(a, b, text, action or infer_action(text), None))
            w.add_sequence(name, scene, joints, out_fps, annotations)
            frames += n
    return {"out": os.path.abspath(out), "sequences": len(sequences), "scenes": len(scenes), "frames": frames}
