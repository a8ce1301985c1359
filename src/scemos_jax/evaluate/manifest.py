"""The evaluation manifest (docs/evaluation.md): the cases every method is run on, built once
from the test split.

W/manifest.json = {"format": "scemos-eval-manifest", "version": 1, "dataset": <dataset identity>,
"split": "test", "fps": model fps, "params": {max_cases, max_frames, min_frames, seed}, "counts":
{test: eligible test annotations, target: those in the navigation or at-target strata, kept: cases,
target_kept}, "cases": [...], "hash": SHA-256 of the canonical JSON of everything else}. A case,
one per test annotation, kept in dataset order. When there are more than max_cases, every
navigation and at-target case is kept first (a seeded subset of them only when they alone exceed
max_cases), and a seeded subset of the in-place cases fills the rest:

    id            "<sequence id>:<annotation index>"
    scene, sequence, annotation
    start         [x, z] metres: the ground-truth root at the annotation's first frame
    yaw           radians: the ground-truth heading there
    instructions  [text]
    frames        model frames to generate: the annotation's length at the model rate, whole tokens,
                  at most max_frames (cases shorter than min_frames are left out)
    capture       [start, end) capture frames of the ground-truth motion (the reference row)
    target        instance id of the target object or null; action: the annotation's action
    stratum       "navigation" (start > 1 m from the target area), "at target" (within 1 m) or
                  "in place" (no target, or stand_up / get_up / step_down): evaluate/cases.py
    start_distance  metres from the start to the target area, or null without a target
    seed          per-case sampling seed (params.seed + case index)
"""

from __future__ import annotations

import hashlib
import json
import math
import pathlib

import numpy as np

from scemos_jax.configs import atomic_write_text
from scemos_jax.errors import DataError, ScemosError

FORMAT = "scemos-eval-manifest"
VERSION = 2
FRAMES_PER_TOKEN = 4


def content_hash(manifest: dict) -> str:
    body = {k: v for k, v in manifest.items() if k != "hash"}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def build_manifest(root: str, fps: float, max_cases: int, max_frames: int, min_frames: int, seed: int,
                   split: str = "test") -> dict:
    """The manifest of dataset `root` (deterministic: same dataset and params -> same bytes). The
    evaluation reports on the test split; `split="val"` builds the same cases of the validation
    rooms, for choosing settings without looking at the test rooms."""
    from scemos_jax.dataset import open_dataset
    from scemos_jax.features.cache import dataset_identity
    from scemos_jax.evaluate.cases import stratum
    from scemos_jax.motion.heading import body_heading

    ds = open_dataset(root)
    if split not in ds.splits:
        raise DataError(f"{root}: the dataset has no {split} split to evaluate on")
    cases = []
    for seq in sorted(ds.sequences(split=split), key=lambda s: s.id):
        joints = np.asarray(seq.joints, np.float64)
        yaw = np.asarray(body_heading(joints))
        for k, a in enumerate(seq.annotations):
            frames = int(math.floor((a.end - a.start) * fps / seq.fps))
            frames = min(frames - frames % FRAMES_PER_TOKEN, int(max_frames) - int(max_frames) % FRAMES_PER_TOKEN)
            if frames < int(min_frames):
                continue
            cases.append({"id": f"{seq.id}:{k}", "scene": seq.scene_id, "sequence": seq.id, "annotation": k,
                          "start": [round(float(joints[a.start, 0, 0]), 6), round(float(joints[a.start, 0, 2]), 6)],
                          "yaw": round(float(yaw[a.start]), 6), "instructions": [a.text], "frames": frames,
                          "capture": [int(a.start), int(a.end)], "target": a.target, "action": a.action})
            name, distance = stratum(ds.scene(seq.scene_id), cases[-1])
            cases[-1].update(stratum=name, start_distance=None if distance is None else round(distance, 6))
    if not cases:
        raise DataError(f"{root}: no {split} annotation is at least {min_frames} model frames long")
    targets = [i for i, c in enumerate(cases) if c["stratum"] != "in place"]
    counts = {split: len(cases), "target": len(targets)}
    cases = [cases[i] for i in _selection(cases, targets, int(max_cases), int(seed))]
    counts.update(kept=len(cases), target_kept=sum(c["stratum"] != "in place" for c in cases))
    for i, c in enumerate(cases):
        c["seed"] = int(seed) + i
    manifest = {"format": FORMAT, "version": VERSION, "dataset": dataset_identity(root), "split": split,
                "fps": float(fps), "params": {"max_cases": int(max_cases), "max_frames": int(max_frames),
                                              "min_frames": int(min_frames), "seed": int(seed)},
                "counts": counts, "cases": cases}
    manifest["hash"] = content_hash(manifest)
    return manifest


def _selection(cases: list, targets: list[int], max_cases: int, seed: int) -> list[int]:
    """Indices (sorted) of the kept cases: every target case first, then in-place ones (seeded)."""
    if len(cases) <= max_cases:
        return list(range(len(cases)))
    rng = np.random.default_rng(seed)
    if len(targets) >= max_cases:
        return sorted(int(i) for i in rng.choice(targets, max_cases, replace=False))
    chosen = set(targets)
    rest = [i for i in range(len(cases)) if i not in chosen]
    return sorted(targets + [int(i) for i in rng.choice(rest, max_cases - len(targets), replace=False)])


def read_manifest(path) -> dict:
    """Load and verify a manifest (format, version, content hash)."""
    path = pathlib.Path(path)
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise DataError(f"{path}: manifest not found") from None
    except json.JSONDecodeError as exc:
        raise DataError(f"{path}: manifest is not valid JSON ({exc})") from None
    if manifest.get("format") != FORMAT:
        raise DataError(f"{path}: not an evaluation manifest (format {manifest.get('format')!r})")
    if manifest.get("version") != VERSION:
        raise DataError(f"{path}: manifest version {manifest.get('version')} (this code reads {VERSION}); "
                        "delete it to build a new one (results are then not comparable with the old)")
    if manifest.get("hash") != content_hash(manifest):
        raise DataError(f"{path}: manifest content does not match its hash (edited or corrupted)")
    return manifest


def manifest_for(path, root: str, fps: float, max_cases: int, max_frames: int, min_frames: int, seed: int) -> dict:
    """The manifest at `path`, built there first when missing; refuses one made for other inputs."""
    from scemos_jax.features.cache import dataset_identity

    path = pathlib.Path(path)
    params = {"max_cases": int(max_cases), "max_frames": int(max_frames), "min_frames": int(min_frames),
              "seed": int(seed)}
    if path.is_file():
        manifest = read_manifest(path)
        if manifest["dataset"] != dataset_identity(root) or manifest["params"] != params or manifest["fps"] != fps:
            raise ScemosError(f"{path} was built for another dataset or other evaluate settings; "
                              "delete it to build a new one (results are then not comparable with the old)")
        return manifest
    manifest = build_manifest(root, fps, max_cases, max_frames, min_frames, seed)
    atomic_write_text(path, json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    return manifest
