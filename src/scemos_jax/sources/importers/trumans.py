"""Import the TRUMANS release into the project's dataset format (docs/trumans.md).

Three passes, each over memory-mapped arrays:
  1. check (`check_release`): the folder layout, array shapes and lengths, segments and cuts,
     augmented clips, frame_id regularity, every actions file, the rooms' meshes and, where a
     release holds both joint sources, the fit of SMPL-X to `human_joints` (all problems are raised
     together, before anything is written; partial data is counted in the import report instead);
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
import hashlib
import json
import os
import re
import shutil
import sys
from typing import Optional

import numpy as np
from tqdm import tqdm

from scemos_jax.sources.importers import action_text, trumans_scene
from scemos_jax.sources.importers.body_joints import FIT_ROWS, SmplxJoints, resolve_smplx_path, rows_joints, smplx_fit
from scemos_jax.sources.importers.trumans_actions import actions_path, read_actions, spans_on_piece
from scemos_jax.sources.importers.trumans_layout import (
    OCCUPANCY_BOUNDS, OCCUPANCY_SHAPE, SMPLX_ARRAYS, Release, Segment, find_segments, natural_key,
    object_mesh_path, open_release,
)
from scemos_jax import folder_safety
from scemos_jax.dataset.types import Annotation
from scemos_jax.dataset.writer import DatasetWriter, write_json, write_npz
from scemos_jax.errors import DataError
from scemos_jax.folder_safety import check_apart, check_dataset_target, remove_tree, target_lock
from scemos_jax.io_utils import atomic_path
from scemos_jax.sources.importers.trumans_report import ImportReport
from scemos_jax.sources.importers.trumans_split import SPLIT_RULES, room_splits

# Bump when the staged files change meaning, so an old staging folder is never reused.
STAGING_VERSION = 2
# Pelvis ground speeds above this (m/s) at the stated --fps suggest the rate is wrong.
MAX_PLAUSIBLE_SPEED = 5.0


@dataclasses.dataclass(frozen=True)
class TrumansOptions:
    fps: float = 30.0                      # capture rate of the release (frames/s), recorded per sequence
    smplx_model: Optional[str] = None      # SMPL-X .npz (or folder): joints without human_joints.npy, and the fit check
    gender: str = "male"                   # the authors fit (and view) TRUMANS with the male model
    betas: Optional[tuple] = None          # body shape for the SMPL-X path (betas.npy, else zeros, when None)
    use_smplx: bool = False                # pose SMPL-X even when human_joints.npy exists
    min_frames: int = 30                   # pieces shorter than this after cutting are dropped
    pose_tolerance_m: float = 0.02         # first-frame object poses closer than this share a scene
    pose_tolerance_deg: float = 2.0
    augmented: bool = False                # import `<segment>_augment<k>` clips too (base actions, object_mat objects)
    split: str = "released"                # a key of trumans_split.SPLIT_RULES
    frame_index: Optional[str] = None      # "frame_id" or "row"; required when some frame_id is not 0…n−1
    overwrite: bool = False
    progress: bool = True


@dataclasses.dataclass
class Checked:
    """What the check pass found: the segments to import and everything decided about them."""

    release: Release
    segments: list                # Segment, in timeline order (originals and accepted augmented clips)
    spans: dict                   # segment name -> [(start, stop, text)] segment-local
    room_split: dict              # referenced room -> split
    report: ImportReport
    settings: dict                # what the staged files depend on
    smplx: Optional[SmplxJoints]  # the SMPL-X joints when they are the joint source


def clean_id(name: str) -> str:
    """A dataset id from a TRUMANS name: characters outside [A-Za-z0-9_.-] become '_'."""
    out = re.sub(r"[^A-Za-z0-9_.\-]", "_", str(name))
    return out if out[:1].isalnum() else "s" + out


def import_trumans(src: str, out: str, options: TrumansOptions = TrumansOptions()) -> dict:
    """Import the TRUMANS folder `src` into a new dataset at `out`; returns a summary dict
    (counts, and `report`: the import report's lines)."""
    out = os.path.abspath(os.fspath(out))
    model = options.smplx_model
    if model is not None and os.path.isdir(model):  # the file read from it: a DST beside it is fine
        model = os.path.join(model, f"SMPLX_{options.gender.upper()}.npz")
    check_apart(out, {"SRC": src, "--smplx-model": model})
    check_dataset_target(out, options.overwrite)
    # One importer per DST: the staging folder beside it is shared by resumed runs.
    with target_lock(out):
        return _import(src, out, options)


def _import(src: str, out: str, options: TrumansOptions) -> dict:
    checked = check_release(src, options)
    release, segments = checked.release, checked.segments
    staging = _staging_folder(out, checked.settings)

    # Pass 2: stage each segment (resumable).
    problems: list[str] = []
    bar = tqdm(total=sum(s.stop - s.start for s in segments), desc="import TRUMANS", unit="frame",
               disable=not options.progress)
    for k, seg in enumerate(segments):
        done = os.path.join(staging, "segments", f"{k:06d}.json")
        if not os.path.isfile(done):
            try:
                _stage_segment(release, seg, k, checked.spans[seg.name], checked.smplx, staging)
            except DataError as exc:
                problems.append(str(exc))
        bar.update(seg.stop - seg.start)
    bar.close()
    if problems:
        raise DataError(f"{release.root}: {len(problems)} segment{'s' if len(problems) != 1 else ''} could not be imported "
                        f"(the others are staged in {staging}; rerun to resume)" + "".join(f"\n  - {p}" for p in problems))

    summary = _write_dataset(checked, staging, out, options)
    shutil.rmtree(staging, ignore_errors=True)
    return summary


def check_trumans(src: str, options: TrumansOptions = TrumansOptions()) -> dict:
    """The check pass alone (nothing is written): a summary with the import report's lines."""
    checked = check_release(src, options, strict=False)
    return {"src": checked.release.root, "segments": len(checked.segments),
            "frames": sum(p.stop - p.start for s in checked.segments for p in s.pieces),
            "report": checked.report.lines(), "import_report": checked.report.to_json(), "checked": checked}


def check_release(src: str, options: TrumansOptions, strict: bool = True) -> Checked:
    """Pass 1. strict=False (the --check mode) reports an unset --frame-index instead of refusing."""
    if not (options.fps > 0 and np.isfinite(options.fps)):
        raise DataError(f"--fps must be a positive number, got {options.fps}")
    if options.split not in SPLIT_RULES:
        raise DataError(f"--split must be one of {', '.join(SPLIT_RULES)}, got {options.split!r}")
    root = os.path.abspath(os.fspath(src))
    has_joints = os.path.isfile(os.path.join(root, "human_joints.npy"))
    need_smplx = options.use_smplx or not has_joints
    if need_smplx and options.smplx_model is None and os.path.isdir(root):
        why = "--use-smplx was given" if has_joints else f"{os.path.join(root, 'human_joints.npy')} is missing"
        raise DataError(f"{why}, so the joints must come from the SMPL-X parameters: pass --smplx-model "
                        f"PATH (a SMPL-X .npz, or a folder with SMPLX_{options.gender.upper()}.npz)")
    release = open_release(root, need_smplx)
    report = ImportReport()
    report.notes += release.notes
    segments = find_segments(release, options.min_frames, options.frame_index or "frame_id", options.progress)

    irregular = [s.name for s in segments if not s.regular_frame_id]
    report.facts["frame_id"] = {"index": options.frame_index or "frame_id", "irregular_segments": len(irregular),
                                "examples": irregular[:10]}
    if irregular and options.frame_index is None and strict:
        raise DataError(f"{release.path('frame_id.npy')}: {len(irregular)} segments have a frame_id that is not "
                        f"0..n-1 (e.g. {irregular[0]!r}): choose how Actions/ and Object_pose/ frames are counted with "
                        f"--frame-index frame_id (by frame_id, cut at its gaps) or --frame-index row (by row offset)")

    chosen, action_files = _choose_segments(release, segments, options, report)
    problems: list[str] = []
    spans: dict = {}
    for seg in chosen:
        spans[seg.name], p, decisions = read_actions(action_files[seg.name], seg.num_local_frames) \
            if action_files[seg.name] else ([], [], {})
        problems += p
        report.count(seg.name, decisions)
    for room in sorted({release.scene_names[s.scene_index] for s in chosen}, key=natural_key):
        mesh = release.path("Scene_mesh", f"{room}.obj")
        if not os.path.isfile(mesh):
            problems.append(f"{mesh}: scene mesh is missing (scene_list.npy names {room!r}, and frames use it)")
    ids: dict = {}
    for seg in chosen:
        ids.setdefault(clean_id(seg.name), []).append(seg.name)
    problems += [f"segment names that become the same id: {v} -> {k}" for k, v in ids.items() if len(v) > 1]
    if problems:
        raise DataError(f"{root}: not a usable TRUMANS release ({len(problems)} problems)"
                        + "".join(f"\n  - {p}" for p in problems))

    # The split ranks every room some frame uses (whatever is imported), so it never depends on options.
    referenced = sorted({release.scene_names[s.scene_index] for s in segments}, key=natural_key)
    room_split = room_splits(referenced, options.split)
    report.facts["scenes"] = {"listed": len(release.scene_names), "referenced": len(referenced),
                              "unreferenced": sorted(set(release.scene_names) - set(referenced), key=natural_key)}
    report.facts["split"] = {"rule": options.split, "text": SPLIT_RULES[options.split],
                             "rooms": {k: sum(v == k for v in room_split.values()) for k in ("train", "val", "test")}}

    smplx, smplx_path, betas, betas_source = _body_model(release, options, chosen, need_smplx, report)
    report.facts["body"] = {"joints": "smplx" if need_smplx else "human_joints.npy",
                            "gender": options.gender if smplx_path else None,
                            "betas": betas_source if smplx_path else None}
    settings = {"staging_version": STAGING_VERSION, "src": root, "fps": float(options.fps),
                "joints": "smplx" if need_smplx else "human_joints.npy",
                "smplx_model": smplx_path if need_smplx else None, "gender": options.gender if need_smplx else None,
                "betas": betas_source if need_smplx else None,
                "betas_sha1": hashlib.sha1(np.ascontiguousarray(betas, np.float32).tobytes()).hexdigest()
                if (need_smplx and betas is not None) else None,
                "min_frames": int(options.min_frames), "num_frames": release.num_frames,
                "augmented": bool(options.augmented), "frame_index": options.frame_index or "frame_id"}
    return Checked(release, chosen, spans, room_split, report, settings, smplx)


def _body_model(release: Release, options: TrumansOptions, chosen: list, need_smplx: bool, report: ImportReport):
    """(SmplxJoints when they are the joint source, model path, betas, where the betas come from).

    Betas: --betas, else betas.npy, else zeros. With both joint sources and a model, the fit of
    SMPL-X to human_joints over up to FIT_ROWS evenly spaced imported rows goes into the report.
    """
    smplx_path, smplx, betas, betas_source = None, None, None, "zeros"
    if options.betas is not None:
        betas, betas_source = np.asarray(options.betas, np.float32), "--betas"
        if release.betas is not None:
            report.notes.append("--betas overrides betas.npy")
    elif release.betas is not None:
        betas = release.betas
        betas_source = f"betas.npy ({'per frame' if betas.ndim == 2 else 'one shape'})"
    has_params = all(n in release.arrays for n in SMPLX_ARRAYS)
    if options.smplx_model is None and has_params and release.has_joints:
        report.notes.append("human_joints.npy and the SMPL-X parameters are both present: pass --smplx-model "
                            "to check that they agree")
    if options.smplx_model is not None and has_params:
        smplx_path = resolve_smplx_path(options.smplx_model, options.gender)
        model = SmplxJoints(smplx_path, betas)
        rows = np.concatenate([np.arange(p.start, p.stop) for s in chosen for p in s.pieces] or [np.zeros(0, int)])
        if release.has_joints and len(rows):
            rows = rows[np.unique(np.linspace(0, len(rows) - 1, min(FIT_ROWS, len(rows))).astype(np.int64))]
            report.facts["smplx_fit"] = smplx_fit(release.arrays, rows, model)
        smplx = model if need_smplx else None
    return smplx, smplx_path, betas, betas_source


def _choose_segments(release: Release, segments: list, options: TrumansOptions, report: ImportReport):
    """(segments to import in timeline order, {name: actions file or None}).

    Augmented clips are skipped unless options.augmented; then a clip is taken when its base
    recording is in the release with the same number of segment-local frames (so the base's
    actions apply frame for frame) and the object arrays can place its objects.
    """
    originals = {s.name: s for s in segments if s.base is None}
    clips = [s for s in segments if s.base is not None]
    skipped: dict = {}
    chosen = list(originals.values())
    files = {s.name: actions_path(release.root, s.name) for s in chosen}
    for clip in clips:
        base = originals.get(clip.base)
        if not options.augmented:
            why = "not requested (--augmented)"
        elif base is None:
            why = "no base recording"
        elif clip.num_local_frames != base.num_local_frames:
            why = "frames differ from the base recording"
        elif not release.has_objects or release.object_names is None:
            why = "no object_flag/object_mat/object_list to place its objects"
        else:
            why = None
        if why:
            skipped.setdefault(why, []).append(clip.name)
            continue
        chosen.append(clip)
        own = actions_path(release.root, clip.name)
        files[clip.name] = own if os.path.isfile(own) else actions_path(release.root, base.name)
    files = {k: (v if os.path.isfile(v) else None) for k, v in files.items()}
    report.facts["augmented"] = {
        "clips": len(clips), "frames": int(sum(c.stop - c.start for c in clips)), "imported": len(chosen) - len(originals),
        "skipped": {why: {"clips": len(v), "examples": v[:5]} for why, v in sorted(skipped.items())}}
    return sorted(chosen, key=lambda s: s.start), files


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
        remove_tree(staging, ours=_is_staging(staging), what="an import staging folder")
        print(f"scemos import-trumans: {staging} was made with other settings; starting over", file=sys.stderr)
    os.makedirs(os.path.join(staging, "segments"))
    _atomic_json(marker, settings)
    return staging


def _is_staging(folder: str) -> bool:
    """Only what `_staging_folder` and `_stage_segment` write (settings.json, segments/<k>.{npz,json}, temporaries)."""
    return folder_safety.only_names(folder, ["settings.json", ".settings.json.*", "segments",
                                             "segments/[0-9]*.npz", "segments/[0-9]*.json", "segments/.*.tmp*"])


def _atomic_json(path: str, obj) -> None:
    with atomic_path(path) as tmp:
        write_json(tmp, obj)


def _stage_segment(release: Release, seg: Segment, k: int, spans: list, smplx, staging: str) -> None:
    """Write segments/<k>.npz (joints and object tracks per piece) and then segments/<k>.json (the marker)."""
    decisions: dict = {}

    def count(more: dict) -> None:
        for key, v in more.items():
            decisions[key] = decisions.get(key, 0) + v

    tracks = {}
    if seg.base is None:
        pose_path = release.path("Object_all", "Object_pose", f"{seg.name}.npy")
        tracks = trumans_scene.read_object_poses(pose_path) if os.path.isfile(pose_path) else {}
        count({"object_pose_short": sum(len(m) < seg.num_local_frames for m in tracks.values())})
    missing: set = set()
    arrays, pieces = {}, []
    for i, piece in enumerate(seg.pieces):
        arrays[f"joints_{i}"] = rows_joints(release.arrays, piece.start, piece.stop, smplx)
        if release.has_objects:
            arrays[f"object_mat_{i}"] = np.asarray(release.arrays["object_mat.npy"][piece.start:piece.stop], np.float32)
            arrays[f"object_flag_{i}"] = np.asarray(release.arrays["object_flag.npy"][piece.start:piece.stop], np.int16)
        if seg.base is None:
            placed, d = trumans_scene.placement_at(tracks, piece.local_start)
            # A short track is counted once per segment (above), a piece that starts past it here.
            d.pop("object_pose_short", None)
        else:  # augmented clips: never the base recording's Object_pose, always the per-frame arrays
            placed, d = trumans_scene.object_mat_placement(release.arrays["object_flag.npy"][piece.start],
                                                           release.arrays["object_mat.npy"][piece.start],
                                                           release.object_names)
        count(d)
        missing |= {n for n in placed if object_mesh_path(release.root, n) is None}
        pieces.append({"start": piece.start, "stop": piece.stop, "local_start": piece.local_start,
                       "annotations": [list(s) for s in spans_on_piece(spans, piece)],
                       "placement": {n: m.tolist() for n, m in placed.items()}})
    for p in pieces:  # an object without a mesh is left out of every placement of the segment
        p["placement"] = {n: m for n, m in p["placement"].items() if n not in missing}
    count({"object_mesh_missing": len(missing)})
    path = os.path.join(staging, "segments", f"{k:06d}")
    with atomic_path(path + ".npz") as tmp:
        write_npz(tmp, arrays)
    _atomic_json(path + ".json", {"segment": seg.name, "base": seg.base, "scene_index": seg.scene_index,
                                  "pieces": pieces, "decisions": {n: v for n, v in sorted(decisions.items()) if v},
                                  "missing_meshes": sorted(missing)})


def _write_dataset(checked: Checked, staging: str, out: str, options: TrumansOptions) -> dict:
    release, segments, report, settings = checked.release, checked.segments, checked.report, checked.settings
    names = release.scene_names
    staged = []
    for k, seg in enumerate(segments):
        with open(os.path.join(staging, "segments", f"{k:06d}.json"), encoding="utf-8") as f:
            meta = json.load(f)
        staged.append(meta)
        report.count(meta["segment"], meta["decisions"])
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
            "frame_index": settings["frame_index"], "augmented": settings["augmented"],
            "split": options.split, "split_rule": SPLIT_RULES[options.split], "room_splits": checked.room_split,
            "pose_tolerance": {"m": options.pose_tolerance_m, "deg": options.pose_tolerance_deg},
            "occupancy": {"file": "scenes/<id>/occupancy.npz", "shape": list(OCCUPANCY_SHAPE),
                          "bounds_min": list(OCCUPANCY_BOUNDS[0]), "bounds_max": list(OCCUPANCY_BOUNDS[1])},
            "sequences": {}, "segments": len(segments),
            "dropped_frames": int(sum(s.stop - s.start for s in segments)
                                  - sum(p.stop - p.start for s in segments for p in s.pieces))}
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
                        mesh_cache[n] = trumans_scene.load_object_mesh(object_mesh_path(release.root, n))
                mesh, objects = trumans_scene.build_scene(geometry, placement, mesh_cache)
                scene_id = f"{clean_id(room)}-p{v}"
                w.add_scene(scene_id, mesh, objects, checked.room_split[room],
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
                    if meta["base"]:
                        info["sequences"][seq_id]["augment_of"] = meta["base"]
                    if len(joints) > 1:
                        speeds.append(np.linalg.norm(np.diff(joints[:, 0, [0, 2]], axis=0), axis=1) * options.fps)
        speed = np.concatenate(speeds) if speeds else np.zeros(1)
        info["pelvis_speed_m_per_s"] = {"median": float(np.median(speed)), "p99": float(np.percentile(speed, 99))}
        if info["pelvis_speed_m_per_s"]["p99"] > MAX_PLAUSIBLE_SPEED:
            report.notes.append(f"99th-percentile pelvis speed {info['pelvis_speed_m_per_s']['p99']:.1f} m/s at "
                                f"--fps {options.fps:g}: is the frame rate right?")
        info["import_report"] = report.to_json()
        # The summary is known only now; the writer serialises `info` when it finishes.
        w.set_info(info)
    return {"out": out, "scenes": sum(len(v) for v in variants.values()), "rooms": len(rooms_used),
            "sequences": len(info["sequences"]), "frames": frames,
            "fps": options.fps, "joints_source": settings["joints"], "report": report.lines()}
