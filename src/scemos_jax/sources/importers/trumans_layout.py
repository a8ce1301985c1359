"""The TRUMANS release on disk: which files exist, their shapes, and the segments of the timeline.

`open_release(src, need_smplx)` memory-maps every per-frame array (never reading the 3.8 M-frame
timeline whole), checks names, shapes and lengths, and raises one `DataError` that lists every
problem; partial object data (one of `object_flag`/`object_mat`) is noted, not refused.
`find_segments(release, ...)` scans `seg_name`, `frame_id`, `scene_flag` and `bad_frames` in
blocks and returns the good runs of each segment (docs/trumans.md, "Segments and cuts").
"""

from __future__ import annotations

import dataclasses
import glob
import os
import re
from typing import Optional

import numpy as np
from tqdm import tqdm

from scemos_jax.errors import DataError
from scemos_jax.sources.importers.restricted_unpickle import load_pickled_npy

# Occupancy grids in Scene/: (300, 100, 400) bool over x in [-3, 3], y in [0, 2], z in [-4, 4] metres.
OCCUPANCY_SHAPE = (300, 100, 400)
OCCUPANCY_BOUNDS = ((-3.0, 0.0, -4.0), (3.0, 2.0, 4.0))

# Arrays with one row per frame of the timeline, and the per-frame shape each must have
# (None: any size on that axis).
PER_FRAME = {
    "seg_name.npy": (), "frame_id.npy": (), "scene_flag.npy": (),
    "human_joints.npy": (None, 3), "human_pose.npy": (63,), "human_orient.npy": (3,),
    "human_transl.npy": (3,), "object_flag.npy": (None,), "object_mat.npy": (None, 4, 4),
}
SMPLX_ARRAYS = ("human_pose.npy", "human_orient.npy", "human_transl.npy")
# Augmented clips are named after the recording they were made from: `<segment>_augment<k>`.
AUGMENT_NAME = re.compile(r"^(?P<base>.+)_augment(?P<k>\d+)$")
# How segment-local frames (what Actions/ and Object_pose/ count) are found from the timeline.
FRAME_INDEX = ("frame_id", "row")
# Frames are scanned in blocks of this many rows (bounded memory).
SCAN_ROWS = 1 << 18


def natural_key(text: str) -> tuple:
    """Sort key that orders digit runs by value: scene_2 < scene_10."""
    return tuple((0, int(t), "") if t.isdigit() else (1, 0, t.lower()) for t in re.split(r"(\d+)", str(text)) if t)


def augment_base(name: str) -> Optional[str]:
    """The recording an augmented clip was made from ('a_augment2' -> 'a'), None for an original."""
    m = AUGMENT_NAME.match(str(name))
    return m.group("base") if m else None


@dataclasses.dataclass
class Release:
    """Memory-mapped arrays of one TRUMANS folder. `arrays[name]` has `num_frames` rows."""

    root: str
    num_frames: int
    arrays: dict                  # file name -> np.ndarray (memmap where possible)
    scene_names: list             # scene_list.npy in its stored order (scene_flag indexes it)
    bad: np.ndarray               # (num_frames,) bool, True = bad frame
    object_names: Optional[list] = None   # object_list.npy: the object of each object_flag column
    betas: Optional[np.ndarray] = None    # betas.npy: (B,) shared or (N, B) per frame
    notes: list = dataclasses.field(default_factory=list)  # release-level decisions, one line each

    def path(self, *parts: str) -> str:
        return os.path.join(self.root, *parts)

    @property
    def has_joints(self) -> bool:
        return "human_joints.npy" in self.arrays

    @property
    def has_objects(self) -> bool:
        return "object_mat.npy" in self.arrays


def object_mesh_path(root: str, name: str) -> Optional[str]:
    """The OBJ of object `name`: `Object_all/Object_mesh/<name>.obj`, else `Object_mesh/<name>.obj`; None when neither exists."""
    for folder in (("Object_all", "Object_mesh"), ("Object_mesh",)):
        path = os.path.join(root, *folder, f"{name}.obj")
        if os.path.isfile(path):
            return path
    return None


def object_mat_file(root: str) -> Optional[str]:
    """The object_mat array's file name: `object_mat.npy`, else the one `object_mat-*.npy` (a release
    was seen with `object_mat-001.npy`); None when there is none. Several candidates are an error."""
    if os.path.isfile(os.path.join(root, "object_mat.npy")):
        return "object_mat.npy"
    found = sorted(os.path.basename(p) for p in glob.glob(os.path.join(glob.escape(root), "object_mat-*.npy")))
    if len(found) > 1:
        raise DataError(f"{root}: several object_mat files ({', '.join(found)}); keep one")
    return found[0] if found else None


def _load_any(path: str) -> np.ndarray:
    """A memmap for plain arrays; the restricted unpickler for object (string) arrays."""
    try:
        return np.load(path, mmap_mode="r", allow_pickle=False)
    except ValueError:
        value = load_pickled_npy(path)
        return np.asarray(value)
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc})") from None


def open_release(src: str, need_smplx: bool) -> Release:
    """Check a TRUMANS folder and memory-map its arrays; one DataError lists every problem.

    need_smplx: True when joints must come from the SMPL-X parameters (no human_joints.npy, or the
    caller forces it); the parameter arrays are then required.
    """
    root = os.path.abspath(os.fspath(src))
    if not os.path.isdir(root):
        raise DataError(f"{root}: not a folder (expected a TRUMANS release)")
    problems: list[str] = []
    required = ["seg_name.npy", "frame_id.npy", "scene_flag.npy", "scene_list.npy"]
    has_joints = os.path.isfile(os.path.join(root, "human_joints.npy"))
    if need_smplx or not has_joints:
        required += list(SMPLX_ARRAYS)
    for name in required:
        if not os.path.isfile(os.path.join(root, name)):
            problems.append(f"{os.path.join(root, name)}: file is missing")
    for folder in ("Scene_mesh", "Actions"):
        if not os.path.isdir(os.path.join(root, folder)):
            problems.append(f"{os.path.join(root, folder)}: folder is missing")
    try:
        mat_file = object_mat_file(root)
    except DataError as exc:
        problems.append(str(exc))
        mat_file = None
    if problems:
        raise DataError(_listing(root, problems))
    notes: list[str] = []
    has_flag = os.path.isfile(os.path.join(root, "object_flag.npy"))
    if has_flag != (mat_file is not None):
        notes.append(f"only {'object_flag.npy' if has_flag else mat_file} is present (object_flag.npy and "
                     f"object_mat.npy come together): no per-frame object tracks, no objects for augmented clips")
    elif mat_file not in (None, "object_mat.npy"):
        notes.append(f"object_mat.npy read from {mat_file}")
    files = {name: name for name in PER_FRAME}
    files["object_mat.npy"] = mat_file or "object_mat.npy"

    arrays: dict = {}
    for name, row_shape in PER_FRAME.items():
        path = os.path.join(root, files[name])
        # SMPL-X parameters are memory-mapped even when human_joints.npy is used: smplx_fit compares them.
        if not os.path.isfile(path):
            continue
        if name.startswith("object_") and not (has_flag and mat_file):
            continue
        try:
            arrays[name] = _load_any(path)
        except DataError as exc:
            problems.append(str(exc))
    try:
        scene_names = [str(s) for s in np.asarray(_load_any(os.path.join(root, "scene_list.npy"))).reshape(-1)]
    except DataError as exc:
        problems.append(str(exc))
        scene_names = []
    if problems:
        raise DataError(_listing(root, problems))

    num_frames = len(arrays["seg_name.npy"])
    for name, array in arrays.items():
        path = os.path.join(root, files[name])
        row_shape = PER_FRAME[name]
        if array.ndim != 1 + len(row_shape) or any(
                want is not None and got != want for got, want in zip(array.shape[1:], row_shape)):
            pretty = ", ".join("*" if s is None else str(s) for s in row_shape)
            problems.append(f"{path}: shape {array.shape}, expected (N{', ' if pretty else ''}{pretty})")
        elif len(array) != num_frames:
            problems.append(f"{path}: {len(array)} rows, but seg_name.npy has {num_frames} frames")
    joints = arrays.get("human_joints.npy")
    if joints is not None and joints.ndim == 3 and joints.shape[1] < 22:
        problems.append(f"{os.path.join(root, 'human_joints.npy')}: {joints.shape[1]} joints per frame, need at least 22")
    for name in ("frame_id.npy", "scene_flag.npy", "object_flag.npy"):
        if name in arrays and arrays[name].dtype.kind not in "iu":
            problems.append(f"{os.path.join(root, name)}: dtype {arrays[name].dtype}, expected integers")
    if not scene_names:
        problems.append(f"{os.path.join(root, 'scene_list.npy')}: lists no scenes")
    if len(set(scene_names)) != len(scene_names):
        problems.append(f"{os.path.join(root, 'scene_list.npy')}: scene names repeat")
    object_names = _object_names(root, arrays, notes) if not problems else None
    betas = _betas(root, num_frames, problems)
    bad = np.zeros(num_frames, bool)
    bad_path = os.path.join(root, "bad_frames.npy")
    if os.path.isfile(bad_path):
        try:
            bad = _bad_mask(np.asarray(_load_any(bad_path)), num_frames, bad_path)
        except DataError as exc:
            problems.append(str(exc))
    if problems:
        raise DataError(_listing(root, problems))
    return Release(root=root, num_frames=num_frames, arrays=arrays, scene_names=scene_names, bad=bad,
                   object_names=object_names, betas=betas, notes=notes)


def _object_names(root: str, arrays: dict, notes: list) -> Optional[list]:
    """object_list.npy (the object of each object_flag column), or None with a note when unusable."""
    if "object_flag.npy" not in arrays:
        return None
    path = os.path.join(root, "object_list.npy")
    if not os.path.isfile(path):
        notes.append("object_list.npy is missing: objects of object_flag/object_mat have no names, "
                     "so augmented clips get no objects")
        return None
    names = [str(n) for n in np.asarray(_load_any(path)).reshape(-1)]
    width = arrays["object_flag.npy"].shape[1]
    if len(names) != width:
        notes.append(f"object_list.npy names {len(names)} objects but object_flag.npy has {width} columns: "
                     f"not used, so augmented clips get no objects")
        return None
    return names


def _betas(root: str, num_frames: int, problems: list) -> Optional[np.ndarray]:
    """betas.npy as (B,) (one shape for the release) or (N, B) (per frame); None when absent."""
    path = os.path.join(root, "betas.npy")
    if not os.path.isfile(path):
        return None
    b = np.asarray(_load_any(path), np.float32)
    if b.ndim == 2 and len(b) == 1:
        b = b[0]
    if not (b.ndim == 1 or (b.ndim == 2 and len(b) == num_frames)) or b.shape[-1] == 0:
        problems.append(f"{path}: shape {b.shape}, expected (B,) or ({num_frames}, B)")
        return None
    return b


def _bad_mask(raw: np.ndarray, num_frames: int, path: str) -> np.ndarray:
    """bad_frames.npy (global timeline row indices, as every TRUMANS loader reads it) as a (N,) bool mask."""
    raw = raw.reshape(-1)
    if raw.dtype.kind not in "iu":
        raise DataError(f"{path}: dtype {raw.dtype}, expected integer global row indices")
    out_of_range = raw[(raw < 0) | (raw >= num_frames)]
    if len(out_of_range):
        raise DataError(f"{path}: {len(out_of_range)} frame indices outside [0, {num_frames}), "
                        f"e.g. {out_of_range[:5].tolist()}")
    mask = np.zeros(num_frames, bool)
    mask[raw] = True
    return mask


def _listing(root: str, problems: list[str]) -> str:
    head = f"{root}: not a usable TRUMANS release ({len(problems)} problem{'s' if len(problems) != 1 else ''})"
    return head + "".join(f"\n  - {p}" for p in problems)


@dataclasses.dataclass(frozen=True)
class Piece:
    """Rows [start, stop) of the timeline: one good run of one segment (a future sequence)."""

    segment: str
    scene_index: int
    start: int
    stop: int
    local_start: int              # segment-local frame of the first row (frame_id, or row offset)


@dataclasses.dataclass
class Segment:
    name: str
    scene_index: int
    start: int                    # first timeline row
    stop: int                     # one past the last row
    num_local_frames: int         # segment-local frames: max frame_id + 1, or rows (--frame-index row)
    pieces: list
    regular_frame_id: bool = True  # frame_id is exactly 0, 1, ..., rows - 1

    @property
    def base(self) -> Optional[str]:
        """The original recording of an augmented clip; None for an original."""
        return augment_base(self.name)


def find_segments(release: Release, min_frames: int, frame_index: str = "frame_id",
                  progress: bool = True) -> list[Segment]:
    """Segments of the timeline in order, each with its good pieces.

    A segment is a maximal run of rows with the same seg_name. Within it, a row is dropped when
    bad_frames marks it; the remaining rows split into pieces wherever a row was dropped or (with
    frame_index "frame_id") frame_id does not increase by exactly 1; pieces shorter than
    `min_frames` are discarded. Segment-local frames are frame_id values ("frame_id") or row
    offsets from the segment's first row ("row"); both agree where frame_id is 0…n−1
    (`Segment.regular_frame_id`). Problems (a segment in two separate runs, a scene_flag that
    changes inside a segment or names no scene) are collected over the whole timeline and raised together.
    """
    if frame_index not in FRAME_INDEX:
        raise DataError(f"--frame-index must be one of {', '.join(FRAME_INDEX)}, got {frame_index!r}")
    names = release.arrays["seg_name.npy"]
    frame_id = release.arrays["frame_id.npy"]
    scene_flag = release.arrays["scene_flag.npy"]
    n = release.num_frames
    problems: list[str] = []
    runs: list[list] = []          # [name, start, stop]
    bar = tqdm(total=n, desc="scan timeline", unit="frame", disable=not progress, leave=False)
    prev_name = None
    for lo in range(0, n, SCAN_ROWS):
        hi = min(n, lo + SCAN_ROWS)
        block = np.asarray(names[lo:hi]).astype(str)
        new_run = np.empty(hi - lo, bool)
        new_run[0] = prev_name is None or block[0] != prev_name
        new_run[1:] = block[1:] != block[:-1]
        for i in np.flatnonzero(new_run):
            if runs:
                runs[-1][2] = lo + int(i)
            runs.append([str(block[i]), lo + int(i), hi])
        prev_name = str(block[-1])
        bar.update(hi - lo)
    bar.close()
    if runs:
        runs[-1][2] = n
    seen: dict[str, int] = {}
    segments: list[Segment] = []
    num_scenes = len(release.scene_names)
    for name, start, stop in runs:
        if name in seen:
            problems.append(f"seg_name.npy: segment {name!r} appears in separate runs (rows {seen[name]} and {start})")
            continue
        seen[name] = start
        flags = np.unique(np.asarray(scene_flag[start:stop]))
        if len(flags) != 1:
            problems.append(f"scene_flag.npy: segment {name!r} (rows {start}-{stop - 1}) changes scene: {flags.tolist()[:5]}")
            continue
        flag = int(flags[0])
        if not 0 <= flag < num_scenes:
            problems.append(f"scene_flag.npy: segment {name!r} (rows {start}-{stop - 1}) names scene index {flag}, "
                            f"but scene_list.npy has {num_scenes} scenes")
            continue
        fid = np.asarray(frame_id[start:stop]).astype(np.int64)
        if fid.min() < 0:
            problems.append(f"frame_id.npy: segment {name!r} has negative frame ids")
            continue
        rows = stop - start
        regular = bool(np.array_equal(fid, np.arange(rows)))
        local = fid if frame_index == "frame_id" else np.arange(rows)
        good = ~release.bad[start:stop]
        # A row starts a new piece where the local frame does not step by one (a gap in the capture).
        cut = np.concatenate([[False], np.diff(local) != 1])
        # A piece starts at a good row whose predecessor is bad, absent, or separated by a gap.
        first = good & np.concatenate([[True], ~good[:-1]]) | (good & cut)
        last = good & np.concatenate([~good[1:] | cut[1:], [True]])
        pieces = [Piece(name, flag, start + int(a), start + int(b) + 1, int(local[a]))
                  for a, b in zip(np.flatnonzero(first), np.flatnonzero(last)) if b + 1 - a >= min_frames]
        segments.append(Segment(name, flag, start, stop, int(local.max()) + 1, pieces, regular))
    if problems:
        raise DataError(_listing(release.root, [os.path.join(release.root, p) for p in problems]))
    return segments
