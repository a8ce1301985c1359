"""Import the TRUMANS release into the project's dataset format (docs/trumans.md).

Three passes, each over memory-mapped arrays:
  1. check: the folder layout, array shapes and lengths, segments and cuts, every actions file
     (all problems are raised together, before anything is written);
  2. stage: per segment, the 22 body joints of its pieces, their annotations, the object tracks
     and the first-frame object placement go into a staging folder beside DST
     (`.<DST name>.import-staging/`), one atomically renamed file per segment, so an interrupted
     import resumes where it stopped;
  3. write: scenes (room + objects per pose configuration) and sequences are streamed through
     `DatasetWriter`, which renames the finished dataset into place; the staging folder is then
     removed. DST never holds a half-written dataset.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import sys
from typing import Optional

import numpy as np
from tqdm import tqdm

from scemos_jax.data.importers import action_text, trumans_scene
from scemos_jax.data.importers.body_joints import SmplxJoints, resolve_smplx_path, rows_joints
from scemos_jax.data.importers.trumans_actions import actions_path, read_actions, spans_on_piece
from scemos_jax.data.importers.trumans_layout import (
    OCCUPANCY_BOUNDS, OCCUPANCY_SHAPE, find_segments, natural_key, open_release,
)
from scemos_jax.data.types import Annotation
from scemos_jax.data.writer import DatasetWriter, write_json, write_npz
from scemos_jax.errors import DataError
from scemos_jax.io_utils import atomic_path

# Bump when the staged files change meaning, so an old staging folder is never reused.
STAGING_VERSION = 1
# Pelvis ground speeds above this (m/s) at the stated --fps suggest the rate is wrong.
MAX_PLAUSIBLE_SPEED = 5.0


@dataclasses.dataclass(frozen=True)
class TrumansOptions:
    fps: float = 30.0                      # capture rate of the release (frames/s), recorded per sequence
    smplx_model: Optional[str] = None      # SMPL-X .npz (or folder) for releases without human_joints.npy
    gender: str = "neutral"
    betas: Optional[tuple] = None          # body shape for the SMPL-X path (zeros when None)
    use_smplx: bool = False                # pose SMPL-X even when human_joints.npy exists
    min_frames: int = 30                   # pieces shorter than this after cutting are dropped
    pose_tolerance_m: float = 0.02         # first-frame object poses closer than this share a scene
    pose_tolerance_deg: float = 2.0
    overwrite: bool = False
    progress: bool = True


def split_of_rank(rank: int, count: int) -> str:
    """The paper's split by natural-sort rank: 70 % train, 10 % val, the rest test (1–70/71–80/81–100)."""
    n_train = max(1, round(0.7 * count))
    n_val = round(0.1 * count)
    return "train" if rank < n_train else "val" if rank < n_train + n_val else "test"


def clean_id(name: str) -> str:
    """A dataset id from a TRUMANS name: characters outside [A-Za-z0-9_.-] become '_'."""
    out = re.sub(r"[^A-Za-z0-9_.\-]", "_", str(name))
    return out if out[:1].isalnum() else "s" + out


def import_trumans(src: str, out: str, options: TrumansOptions = TrumansOptions()) -> dict:
    """Import the TRUMANS folder `src` into a new dataset at `out`; returns a summary dict."""
    if not (options.fps > 0 and np.isfinite(options.fps)):
        raise DataError(f"--fps must be a positive number, got {options.fps}")
    root = os.path.abspath(os.fspath(src))
    out = os.path.abspath(os.fspath(out))
    if os.path.exists(out) and not options.overwrite:
        raise DataError(f"{out}: already exists; pass --overwrite to replace it")
    has_joints = os.path.isfile(os.path.join(root, "human_joints.npy"))
    need_smplx = options.use_smplx or not has_joints
    if need_smplx and options.smplx_model is None and os.path.isdir(root):
        why = "--use-smplx was given" if has_joints else f"{os.path.join(root, 'human_joints.npy')} is missing"
        raise DataError(f"{why}, so the joints must come from the SMPL-X parameters: pass --smplx-model "
                        f"PATH (a SMPL-X .npz, or a folder with SMPLX_{options.gender.upper()}.npz)")
    release = open_release(root, need_smplx)
    smplx_path = resolve_smplx_path(options.smplx_model, options.gender) if need_smplx else None
    segments = find_segments(release, options.min_frames, options.progress)

    # Pass 1: every actions file, so a broken release is refused before any work.
    problems: list[str] = []
    spans: dict[str, list] = {}
    for seg in segments:
        path = actions_path(root, seg.name)
        if os.path.isfile(path):
            spans[seg.name], p = read_actions(path, seg.num_local_frames)
            problems += p
        else:
            spans[seg.name] = []
    if problems:
        raise DataError(f"{root}: not a usable TRUMANS release ({len(problems)} problems)"
                        + "".join(f"\n  - {p}" for p in problems))

    ids = {}
    for seg in segments:
        ids.setdefault(clean_id(seg.name), []).append(seg.name)
    clashes = {k: v for k, v in ids.items() if len(v) > 1}
    if clashes:
        raise DataError(f"{root}: segment names that become the same id: " + "; ".join(f"{v} -> {k}" for k, v in clashes.items()))

    settings = {"staging_version": STAGING_VERSION, "src": root, "fps": float(options.fps),
                "joints": "smplx" if need_smplx else "human_joints.npy",
                "smplx_model": smplx_path, "gender": options.gender if need_smplx else None,
                "betas": list(map(float, options.betas)) if (need_smplx and options.betas) else None,
                "min_frames": int(options.min_frames), "num_frames": release.num_frames}
    staging = _staging_folder(out, settings)
    smplx = SmplxJoints(smplx_path, options.betas) if need_smplx else None

    # Pass 2: stage each segment (resumable).
    bar = tqdm(total=sum(s.stop - s.start for s in segments), desc="import TRUMANS", unit="frame",
               disable=not options.progress)
    for k, seg in enumerate(segments):
        done = os.path.join(staging, "segments", f"{k:06d}.json")
        if not os.path.isfile(done):
            try:
                _stage_segment(release, seg, k, spans[seg.name], smplx, staging)
            except DataError as exc:
                problems.append(str(exc))
        bar.update(seg.stop - seg.start)
    bar.close()
    if problems:
        raise DataError(f"{root}: {len(problems)} segment{'s' if len(problems) != 1 else ''} could not be imported "
                        f"(the others are staged in {staging}; rerun to resume)" + "".join(f"\n  - {p}" for p in problems))

    summary = _write_dataset(release, segments, staging, out, options, settings)
    shutil.rmtree(staging, ignore_errors=True)
    return summary


def _staging_folder(out: str, settings: dict) -> str:
    """The staging folder for `out`, reused only when it was made with the same settings."""
    staging = os.path.join(os.path.dirname(out), f".{os.path.basename(out)}.import-staging")
    marker = os.path.join(staging, "settings.json")
    if os.path.isdir(staging):
        try:
            with open(marker, encoding="utf-8") as f:
                same = json.load(f) == json.loads(json.dumps(settings))
        except (OSError, ValueError):
            same = False
        if same:
            return staging
        print(f"scemos import-trumans: {staging} was made with other settings; starting over", file=sys.stderr)
        shutil.rmtree(staging)
    os.makedirs(os.path.join(staging, "segments"))
    _atomic_json(marker, settings)
    return staging


def _atomic_json(path: str, obj) -> None:
    with atomic_path(path) as tmp:
        write_json(tmp, obj)


def _stage_segment(release, seg, k: int, spans: list, smplx, staging: str) -> None:
    """Write segments/<k>.npz (joints and object tracks per piece) and then segments/<k>.json (the marker)."""
    pose_path = release.path("Object_all", "Object_pose", f"{seg.name}.npy")
    poses = trumans_scene.read_object_poses(pose_path, seg.num_local_frames) if os.path.isfile(pose_path) else {}
    missing = [n for n in poses if not os.path.isfile(release.path("Object_all", "Object_mesh", f"{n}.obj"))]
    if missing:
        raise DataError(f"{pose_path}: objects without a mesh in {release.path('Object_all', 'Object_mesh')}: "
                        + ", ".join(sorted(missing)))
    arrays, pieces = {}, []
    for i, piece in enumerate(seg.pieces):
        arrays[f"joints_{i}"] = rows_joints(release.arrays, piece.start, piece.stop, smplx)
        if release.has_objects:
            arrays[f"object_mat_{i}"] = np.asarray(release.arrays["object_mat.npy"][piece.start:piece.stop], np.float32)
            arrays[f"object_flag_{i}"] = np.asarray(release.arrays["object_flag.npy"][piece.start:piece.stop], np.int16)
        pieces.append({"start": piece.start, "stop": piece.stop, "local_start": piece.local_start,
                       "annotations": [list(s) for s in spans_on_piece(spans, piece)],
                       "placement": {n: m[piece.local_start].tolist() for n, m in poses.items()}})
    path = os.path.join(staging, "segments", f"{k:06d}")
    with atomic_path(path + ".npz") as tmp:
        write_npz(tmp, arrays)
    _atomic_json(path + ".json", {"segment": seg.name, "scene_index": seg.scene_index, "pieces": pieces})


def _write_dataset(release, segments, staging: str, out: str, options: TrumansOptions, settings: dict) -> dict:
    names = release.scene_names
    order = sorted(range(len(names)), key=lambda i: natural_key(names[i]))
    room_split = {names[i]: split_of_rank(rank, len(names)) for rank, i in enumerate(order)}
    staged = []
    for k, seg in enumerate(segments):
        with open(os.path.join(staging, "segments", f"{k:06d}.json"), encoding="utf-8") as f:
            staged.append(json.load(f))
    # Pose configurations per room, in timeline order: a piece joins the first variant it matches.
    variants: dict[str, list] = {}
    piece_scene = []
    for meta in staged:
        room = names[meta["scene_index"]]
        for p in meta["pieces"]:
            placement = {n: np.asarray(m) for n, m in p["placement"].items()}
            found = variants.setdefault(room, [])
            for v, other in enumerate(found):
                if trumans_scene.same_poses(placement, other, options.pose_tolerance_m, options.pose_tolerance_deg):
                    break
            else:
                found.append(placement)
                v = len(found) - 1
            piece_scene.append(f"{clean_id(room)}-p{v}")
    rooms_used = sorted(variants, key=natural_key)
    info = {"fps": float(options.fps), "joints_source": settings["joints"],
            "smplx_model": os.path.basename(settings["smplx_model"]) if settings["smplx_model"] else None,
            "gender": settings["gender"], "betas": settings["betas"], "min_frames": int(options.min_frames),
            "split_rule": "scenes in natural sort order of scene_list.npy: first round(0.7 S) train, next round(0.1 S) val, rest test",
            "room_splits": {r: room_split[r] for r in sorted(names, key=natural_key)},
            "pose_tolerance": {"m": options.pose_tolerance_m, "deg": options.pose_tolerance_deg},
            "occupancy": {"file": "scenes/<id>/occupancy.npz", "shape": list(OCCUPANCY_SHAPE),
                          "bounds_min": list(OCCUPANCY_BOUNDS[0]), "bounds_max": list(OCCUPANCY_BOUNDS[1])},
            "sequences": {}, "segments": len(segments),
            "dropped_frames": int(release.num_frames - sum(p.stop - p.start for s in segments for p in s.pieces))}
    scene_objects: dict[str, list] = {}
    speeds = []
    frames = 0
    with DatasetWriter(out, name="trumans", source="trumans", info={}, overwrite=options.overwrite) as w:
        mesh_cache: dict[str, tuple] = {}
        for room in tqdm(rooms_used, desc="scenes", unit="room", disable=not options.progress, leave=False):
            geometry = trumans_scene.load_room(release.path("Scene_mesh", f"{room}.obj"), room)
            occupancy = trumans_scene.load_occupancy(release.path("Scene", f"{room}.npy"), OCCUPANCY_SHAPE)
            for v, placement in enumerate(variants[room]):
                for n in placement:
                    if n not in mesh_cache:
                        mesh_cache[n] = trumans_scene.load_object_mesh(release.path("Object_all", "Object_mesh", f"{n}.obj"))
                mesh, objects = trumans_scene.build_scene(geometry, placement, mesh_cache)
                scene_id = f"{clean_id(room)}-p{v}"
                w.add_scene(scene_id, mesh, objects, room_split[room],
                            room={"trumans_room": room, "object_poses": {n: m.tolist() for n, m in sorted(placement.items())}})
                scene_objects[scene_id] = objects
                if occupancy is not None:
                    w.add_scene_file(scene_id, "occupancy", {
                        "packed": np.packbits(occupancy.reshape(-1)), "shape": np.asarray(OCCUPANCY_SHAPE, np.int32),
                        "bounds_min": np.asarray(OCCUPANCY_BOUNDS[0], np.float32),
                        "bounds_max": np.asarray(OCCUPANCY_BOUNDS[1], np.float32)})
        it = iter(piece_scene)
        for k, meta in enumerate(tqdm(staged, desc="sequences", unit="segment", disable=not options.progress, leave=False)):
            with np.load(os.path.join(staging, "segments", f"{k:06d}.npz"), allow_pickle=False) as z:
                for i, p in enumerate(meta["pieces"]):
                    scene_id = next(it)
                    joints = z[f"joints_{i}"]
                    anns = [Annotation(a, b, text, action_text.infer_action(text),
                                       action_text.find_target(text, scene_objects[scene_id], joints[b - 1, 0]))
                            for a, b, text in p["annotations"]]
                    extras = {"object_mat": z[f"object_mat_{i}"], "object_flag": z[f"object_flag_{i}"]} \
                        if release.has_objects else None
                    seq_id = f"{clean_id(meta['segment'])}.{i}"
                    w.add_sequence(seq_id, scene_id, joints, options.fps, anns, extras)
                    frames += len(joints)
                    info["sequences"][seq_id] = {"segment": meta["segment"], "first_frame": p["local_start"]}
                    if len(joints) > 1:
                        speeds.append(np.linalg.norm(np.diff(joints[:, 0, [0, 2]], axis=0), axis=1) * options.fps)
        speed = np.concatenate(speeds) if speeds else np.zeros(1)
        info["pelvis_speed_m_per_s"] = {"median": float(np.median(speed)), "p99": float(np.percentile(speed, 99))}
        # The summary is known only now; the writer serialises `info` when it finishes.
        w.set_info(info)
    if info["pelvis_speed_m_per_s"]["p99"] > MAX_PLAUSIBLE_SPEED:
        print(f"scemos import-trumans: warning: 99th-percentile pelvis speed "
              f"{info['pelvis_speed_m_per_s']['p99']:.1f} m/s at --fps {options.fps:g}: is the frame rate right?",
              file=sys.stderr)
    return {"out": out, "scenes": sum(len(v) for v in variants.values()), "rooms": len(rooms_used),
            "sequences": len(info["sequences"]), "frames": frames,
            "fps": options.fps, "joints_source": settings["joints"]}
