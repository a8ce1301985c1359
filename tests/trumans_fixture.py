"""Write a tiny folder in the TRUMANS release layout (docs/trumans.md) for tests.

Four rooms in `scene_list.npy` with UUID-like names, of which two are used by frames (LIVING and
BED; natural order puts LIVING first) and two are not (SPARE_A has a mesh, SPARE_B has none; both
sort before the used ones). Original segments: three with bad frames, one ("2023-01-03@08-00-00")
whose frame_id has a gap, a short object track (bottle), a track with NaN (lamp), an object without
a mesh (vase_9), a sit action over an office chair whose seat is offset from its origin (so the
Euler angles decide where it lands) and an action running past its segment. Augmented clips: one
that maps onto its base recording (objects only in object_flag/object_mat, row-vector convention),
one with a different length and one without a base. Also the per-frame object tracks with
object_list.npy, occupancy grids, and both joint sources (`human_joints.npy` and the SMPL-X
parameters). `write_trumans_release(root, scale=k)` makes every segment k times longer (k = 4 gives
sequences long enough for 80-frame windows at 10 fps).
"""

from __future__ import annotations

import os

import numpy as np
from scipy.spatial.transform import Rotation

LIVING = "9d1c2e3f-4a5b-4c6d-8e7f-0a1b2c3d4e5f"
BED = "10ab2c3d-4e5f-4a6b-9c7d-8e9f0a1b2c3d"
SPARE_A = "00aa1b2c-3d4e-4f5a-8b6c-7d8e9f0a1b2c"
SPARE_B = "00bb1b2c-3d4e-4f5a-8b6c-7d8e9f0a1b2c"
SCENE_LIST = [BED, LIVING, SPARE_A, SPARE_B]
OBJECT_LIST = ["office_chair", "chair_3"]          # the objects of object_flag's columns
GAP_SEGMENT = "2023-01-03@08-00-00"
AUGMENT_OK = "2023-01-01@10-05-00_augment1"
# The sit action of GAP_SEGMENT ends at this segment-local frame (scaled), where the chair must be under the pelvis.
SIT_END = 45
OFFICE_YAW = 1.1                                   # rad, about y, of the office chair in GAP_SEGMENT
AUGMENT_YAW = 0.6                                  # rad, the row-vector object_mat rotation in AUGMENT_OK
AUGMENT_OFFSET = (1.0, 0.0, -2.0)


def _box(lo, hi):
    """Vertices (8, 3) and quad faces (6, 4) (1-based, OBJ order) of an axis-aligned box."""
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    v = [(x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1), (x0, y1, z0), (x1, y1, z0), (x1, y1, z1), (x0, y1, z1)]
    f = [(1, 2, 3, 4), (5, 8, 7, 6), (1, 5, 6, 2), (2, 6, 7, 3), (3, 7, 8, 4), (4, 8, 5, 1)]
    return v, f


def write_obj(path, parts):
    """An OBJ with one `o` statement per (name, (lo, hi)) box part."""
    lines, base = [], 0
    for name, (lo, hi) in parts:
        v, f = _box(lo, hi)
        lines.append(f"o {name}")
        lines += [f"v {a:.4f} {b:.4f} {c:.4f}" for a, b, c in v]
        lines += ["f " + " ".join(str(base + i) for i in face) for face in f]
        base += len(v)
    with open(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")


ROOMS = {
    LIVING: [("floor", ((-3, -0.02, -4), (3, 0, 4))), ("Wall_north", ((-3, 0, 3.9), (3, 2.5, 4))),
             ("sofa_01", ((1.0, 0, 1.0), (2.5, 0.8, 1.9)))],
    BED: [("floor", ((-3, -0.02, -4), (3, 0, 4))), ("bed_big", ((-2.5, 0, -3), (-0.5, 0.6, -1)))],
    SPARE_A: [("floor", ((-3, -0.02, -4), (3, 0, 4)))],
}

# (name, room, frames, bad segment-local frames, actions lines or None, object poses {name: location} or None)
SEGMENTS = [
    ("2023-01-01@10-00-00", LIVING, 100, [40, 41, 42],
     ["0\t30\tWalk to the sofa and sit down", "35\t60\tstand up from the sofa", "70\t99\tpick up the bottle"],
     {"chair_3": (0.5, 0.0, -1.0), "bottle": (1.2, 0.8, 1.2)}),
    ("2023-01-01@10-05-00", LIVING, 80, [],
     ["0\t79\twalk to the chair"],
     {"chair_3": (-1.5, 0.0, 2.0), "bottle": (1.2, 0.8, 1.2)}),
    ("2023-01-02@09-00-00", BED, 60, [50],
     ["0\t45\tlie down on the bed", "46\t59\tturn around"],
     None),
    # frame_id 0..29 then 40..69 (60 rows); the last action runs past frame 69.
    (GAP_SEGMENT, LIVING, 60, [],
     ["0\t20\twalk to the chair", f"21\t{SIT_END}\tsit down on the office chair", "50\t80\tstand up"],
     "gap"),
    (AUGMENT_OK, LIVING, 80, [], None, None),
    ("2023-01-01@10-05-00_augment2", LIVING, 70, [], None, None),
    ("2023-01-05@12-00-00_augment1", BED, 40, [], None, None),
]
OBJECT_MESHES = {"chair_3": ((-0.25, 0, -0.25), (0.25, 0.9, 0.25)), "bottle": ((-0.04, 0, -0.04), (0.04, 0.25, 0.04)),
                 "office_chair": ((0.3, 0, -0.25), (0.8, 0.5, 0.25)), "lamp": ((-0.1, 0, -0.1), (0.1, 1.5, 0.1))}
SEAT_CENTRE = np.array([0.55, 0.0, 0.0])           # office chair seat centre in object coordinates


def _frame_ids(name, frames, scale):
    if name == GAP_SEGMENT:
        return list(range(30 * scale)) + list(range(40 * scale, 70 * scale))
    return list(range(frames))


def pelvis_of_rows(rows):
    """(R, 3) fixture pelvis (the SMPL-X transl) of timeline rows: a smooth path at 0.9 m."""
    t = np.asarray(rows) / 30.0
    return np.stack([np.sin(t * 0.5) * 2, 0.9 + 0.02 * np.sin(t * 7), np.cos(t * 0.4) * 2], axis=1)


def _gap_segment_poses(row0, scale):
    """Object_pose entries of GAP_SEGMENT: an office chair under the pelvis at the end of the sit action,
    a short bottle track, a lamp with NaN at first, and vase_9 (no mesh)."""
    local = 70 * scale
    sit_local = (SIT_END + 1) * scale - 1
    sit_row = row0 + sit_local - 10 * scale         # frame_id skips 10 * scale frames at row 30 * scale
    pelvis = pelvis_of_rows([sit_row])[0]
    rot = Rotation.from_euler("xyz", [0.0, OFFICE_YAW, 0.0])
    loc = np.array([pelvis[0], 0.0, pelvis[2]]) - rot.apply(SEAT_CENTRE)
    lamp = np.tile([2.0, 0.0, -3.0], (local, 1))
    lamp[: 35 * scale] = np.nan
    return {
        "office_chair": {"location": np.tile(loc, (local, 1)), "rotation": np.tile([0.0, OFFICE_YAW, 0.0], (local, 1))},
        "bottle": {"location": np.tile([1.2, 0.8, 1.2], (20 * scale, 1)), "rotation": np.zeros((20 * scale, 3))},
        "lamp": {"location": lamp, "rotation": np.zeros((local, 3))},
        "vase_9": {"location": np.tile([0.0, 0.8, 0.0], (local, 1)), "rotation": np.zeros((local, 3))},
    }


def augment_matrix():
    """The row-vector object_mat (4, 4) of the office chair in AUGMENT_OK: world = v @ M[:3, :3] + M[:3, 3]."""
    m = np.eye(4, dtype=np.float32)
    m[:3, :3] = Rotation.from_euler("y", AUGMENT_YAW).as_matrix().T
    m[:3, 3] = AUGMENT_OFFSET
    return m


def write_trumans_release(root, *, scale=1, seed=0, with_joints=True, occupancy=True, num_joints=24):
    """Write the folder; returns a dict of what was written (for assertions).

    Returns {"joints": (N, 24, 3) float32, "pose", "orient", "transl", "segments": [(name, start row, rows)],
    "bad_rows": [int], "scale": scale, "object_mat"}.
    """
    rng = np.random.default_rng(seed)
    os.makedirs(root, exist_ok=True)
    for sub in ("Scene_mesh", "Scene", "Actions", "Object_all/Object_mesh", "Object_all/Object_pose"):
        os.makedirs(os.path.join(root, sub), exist_ok=True)
    for room, parts in ROOMS.items():
        write_obj(os.path.join(root, "Scene_mesh", f"{room}.obj"), parts)
        if occupancy:
            grid = np.zeros((300, 100, 400), bool)
            grid[:, 0, :] = True  # the floor layer
            np.save(os.path.join(root, "Scene", f"{room}.npy"), grid)
    for name, box in OBJECT_MESHES.items():
        write_obj(os.path.join(root, "Object_all", "Object_mesh", f"{name}.obj"), [(name, box)])

    seg_names, frame_ids, flags, bad_rows, segments = [], [], [], [], []
    row = 0
    for name, room, frames, bad, actions, poses in SEGMENTS:
        frames *= scale
        seg_names += [name] * frames
        frame_ids += _frame_ids(name, frames, scale)
        flags += [SCENE_LIST.index(room)] * frames
        bad_rows += [row + b * scale for b in bad]
        segments.append((name, row, frames))
        if actions is not None:
            with open(os.path.join(root, "Actions", f"{name}.txt"), "w") as fh:
                for line in actions:
                    s, e, text = line.split("\t")
                    fh.write(f"{int(s) * scale}\t{(int(e) + 1) * scale - 1}\t{text}\n")
        if poses == "gap":
            entry = _gap_segment_poses(row, scale)
        elif poses is not None:
            entry = {}
            for obj, loc in poses.items():
                track = np.tile(np.asarray(loc, np.float64), (frames, 1))
                track[:, 0] += np.linspace(0, 0.3, frames)  # the object is carried a little
                rot = np.zeros((frames, 3))
                rot[:, 1] = 0.3
                entry[obj] = {"location": track, "rotation": rot}
        if poses is not None:
            np.save(os.path.join(root, "Object_all", "Object_pose", f"{name}.npy"), entry, allow_pickle=True)
        row += frames
    n = row
    rest = rng.normal(size=(num_joints, 3)) * 0.3
    rest[0] = 0
    pelvis = pelvis_of_rows(np.arange(n))
    joints = (pelvis[:, None] + rest[None] + rng.normal(size=(n, num_joints, 3)) * 0.005).astype(np.float32)
    pose = (rng.normal(size=(n, 63)) * 0.2).astype(np.float32)
    orient = (rng.normal(size=(n, 3)) * 0.3).astype(np.float32)
    transl = pelvis.astype(np.float32)
    if with_joints:
        np.save(os.path.join(root, "human_joints.npy"), joints)
    np.save(os.path.join(root, "human_pose.npy"), pose)
    np.save(os.path.join(root, "human_orient.npy"), orient)
    np.save(os.path.join(root, "human_transl.npy"), transl)
    np.save(os.path.join(root, "seg_name.npy"), np.asarray(seg_names, dtype=object), allow_pickle=True)
    np.save(os.path.join(root, "frame_id.npy"), np.asarray(frame_ids, np.int64))
    np.save(os.path.join(root, "scene_flag.npy"), np.asarray(flags, np.int64))
    np.save(os.path.join(root, "scene_list.npy"), np.asarray(SCENE_LIST))
    np.save(os.path.join(root, "bad_frames.npy"), np.asarray(bad_rows, np.int64))
    np.save(os.path.join(root, "object_list.npy"), np.asarray(OBJECT_LIST))
    object_flag = np.full((n, len(OBJECT_LIST)), -1, np.int64)
    object_mat = np.tile(np.eye(4, dtype=np.float32), (n, 5, 1, 1))
    object_mat[:, 0, 0, 3] = np.linspace(0, 1, n)
    aug = dict((s[0], s) for s in segments)[AUGMENT_OK]
    object_flag[aug[1]:aug[1] + aug[2], 0] = 1      # the office chair, in slot 1
    object_mat[aug[1]:aug[1] + aug[2], 1] = augment_matrix()
    np.save(os.path.join(root, "object_flag.npy"), object_flag)
    np.save(os.path.join(root, "object_mat.npy"), object_mat)
    return {"joints": joints, "pose": pose, "orient": orient, "transl": transl, "segments": segments,
            "bad_rows": bad_rows, "scale": scale, "object_mat": object_mat}
