"""Write a tiny folder in the TRUMANS release layout (docs/trumans.md) for tests.

Two rooms ("room10", "room2": natural order puts room2 first), three segments, bad frames that cut
two of them, actions files, object poses as pickled dicts inside `.npy` files, object meshes, the
per-frame object tracks, occupancy grids, and both joint sources (`human_joints.npy` and the SMPL-X
parameters). `write_trumans_release(root, scale=k)` makes every segment k times longer (k = 4 gives
sequences long enough for 80-frame windows at 10 fps).
"""

from __future__ import annotations

import os

import numpy as np

SCENE_LIST = ["room10", "room2"]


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
    "room2": [("floor", ((-3, -0.02, -4), (3, 0, 4))), ("Wall_north", ((-3, 0, 3.9), (3, 2.5, 4))),
              ("sofa_01", ((1.0, 0, 1.0), (2.5, 0.8, 1.9)))],
    "room10": [("floor", ((-3, -0.02, -4), (3, 0, 4))), ("bed_big", ((-2.5, 0, -3), (-0.5, 0.6, -1)))],
}

# (name, room, frames, bad segment-local frames, actions lines, object poses {name: location})
SEGMENTS = [
    ("2023-01-01@10-00-00", "room2", 100, [40, 41, 42],
     ["0\t30\tWalk to the sofa and sit down", "35\t60\tstand up from the sofa", "70\t99\tpick up the bottle"],
     {"chair_3": (0.5, 0.0, -1.0), "bottle": (1.2, 0.8, 1.2)}),
    ("2023-01-01@10-05-00", "room2", 80, [],
     ["0\t79\twalk to the chair"],
     {"chair_3": (-1.5, 0.0, 2.0), "bottle": (1.2, 0.8, 1.2)}),
    ("2023-01-02@09-00-00", "room10", 60, [50],
     ["0\t45\tlie down on the bed", "46\t59\tturn around"],
     None),
]
OBJECT_MESHES = {"chair_3": ((-0.25, 0, -0.25), (0.25, 0.9, 0.25)), "bottle": ((-0.04, 0, -0.04), (0.04, 0.25, 0.04))}


def write_trumans_release(root, *, scale=1, seed=0, with_joints=True, occupancy=True, num_joints=24):
    """Write the folder; returns a dict of what was written (for assertions).

    Returns {"joints": (N, 24, 3) float32, "pose", "orient", "transl", "segments": [(name, start row, frames)],
    "bad_rows": [int], "scale": scale}.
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
        frame_ids += list(range(frames))
        flags += [SCENE_LIST.index(room)] * frames
        bad_rows += [row + b * scale for b in bad]
        segments.append((name, row, frames))
        with open(os.path.join(root, "Actions", f"{name}.txt"), "w") as fh:
            for line in actions:
                s, e, text = line.split("\t")
                fh.write(f"{int(s) * scale}\t{(int(e) + 1) * scale - 1}\t{text}\n")
        if poses is not None:
            entry = {}
            for obj, loc in poses.items():
                track = np.tile(np.asarray(loc, np.float64), (frames, 1))
                track[:, 0] += np.linspace(0, 0.3, frames)  # the object is carried a little
                rot = np.zeros((frames, 3))
                rot[:, 1] = 0.3
                entry[obj] = {"location": track, "rotation": rot}
            np.save(os.path.join(root, "Object_all", "Object_pose", f"{name}.npy"), entry, allow_pickle=True)
        row += frames
    n = row
    t = np.arange(n) / 30.0
    rest = rng.normal(size=(num_joints, 3)) * 0.3
    rest[0] = 0
    pelvis = np.stack([np.sin(t * 0.5) * 2, 0.9 + 0.02 * np.sin(t * 7), np.cos(t * 0.4) * 2], axis=1)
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
    object_flag = np.full((n, 2), -1, np.int64)
    object_flag[: n // 2, 0] = 0
    object_mat = np.tile(np.eye(4, dtype=np.float32), (n, 5, 1, 1))
    object_mat[:, 0, 0, 3] = np.linspace(0, 1, n)
    np.save(os.path.join(root, "object_flag.npy"), object_flag)
    np.save(os.path.join(root, "object_mat.npy"), object_mat)
    return {"joints": joints, "pose": pose, "orient": orient, "transl": transl, "segments": segments,
            "bad_rows": bad_rows, "scale": scale, "object_mat": object_mat}
