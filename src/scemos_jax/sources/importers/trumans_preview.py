"""`scemos import-trumans --preview DIR`: a top-view PNG per segment, to check a release by eye.

For the first segments (sit actions first) that have an `Object_pose` file: the room, the objects
placed from `Object_pose` at the frame where the first sit action ends (else where the pelvis is
lowest), the pelvis path and the pelvis at that frame. Each PNG comes with a line that says whether
the pelvis lies inside the footprint of a placed object, measured in the object's own frame (so
a wrong Euler convention or a wrong frame index shows up as "not inside").
"""

from __future__ import annotations

import os

import numpy as np

from scemos_jax.sources.importers import action_text, trumans_scene
from scemos_jax.sources.importers.body_joints import rows_joints
from scemos_jax.sources.importers.trumans_layout import object_mesh_path


def write_previews(checked, out_dir: str, count: int, fps: float) -> list[str]:
    """Write up to `count` PNGs into `out_dir`; returns one line per PNG."""
    release = checked.release
    candidates = [s for s in checked.segments if s.base is None
                  and os.path.isfile(release.path("Object_all", "Object_pose", f"{s.name}.npy"))]
    sits = {s.name: [b for a, b, text in checked.spans[s.name] if action_text.infer_action(text) == "sit"]
            for s in candidates}
    candidates.sort(key=lambda s: not sits[s.name])   # stable: timeline order within each group
    lines = []
    for seg in candidates[:max(0, count)]:
        lines.append(_preview_segment(checked, seg, sits[seg.name], out_dir, fps))
    return lines


def _local_frames(release, seg, frame_index: str) -> np.ndarray:
    """(rows,) segment-local frame of each row of `seg`."""
    if frame_index == "row":
        return np.arange(seg.stop - seg.start)
    return np.asarray(release.arrays["frame_id.npy"][seg.start:seg.stop]).astype(np.int64)


def _preview_segment(checked, seg, sit_ends: list, out_dir: str, fps: float) -> str:
    from scemos_jax.viz.segment_top_view import write_segment_top_view

    release = checked.release
    pelvis = rows_joints(release.arrays, seg.start, seg.stop, checked.smplx)[:, 0]
    local = _local_frames(release, seg, checked.settings["frame_index"])
    good = ~release.bad[seg.start:seg.stop]
    if sit_ends:
        # The row whose local frame is nearest the end of the first sit action (its last frame).
        row = int(np.argmin(np.abs(local - (sit_ends[0] - 1)) + np.where(good, 0, 1 << 30)))
        why = "end of the first sit action"
    else:
        row = int(np.argmin(np.where(good, pelvis[:, 1], np.inf)))
        why = "lowest pelvis"
    tracks = trumans_scene.read_object_poses(release.path("Object_all", "Object_pose", f"{seg.name}.npy"))
    placed, _ = trumans_scene.placement_at(tracks, int(local[row]))
    meshes = {n: trumans_scene.load_object_mesh(object_mesh_path(release.root, n))
              for n in placed if object_mesh_path(release.root, n)}
    placed = {n: m for n, m in placed.items() if n in meshes}
    room_name = release.scene_names[seg.scene_index]
    room = trumans_scene.load_room(release.path("Scene_mesh", f"{room_name}.obj"), room_name)
    mesh, objects = trumans_scene.build_scene(room, placed, meshes)
    movable = objects[len(objects) - len(placed):]     # build_scene puts placed objects last, by name
    hit, nearest = None, None
    for obj, name in zip(movable, sorted(placed)):
        inside, dist = _footprint_test(placed[name], meshes[name][0], pelvis[row])
        if inside and hit is None:
            hit = (obj, name)
        if nearest is None or dist < nearest[2]:
            nearest = (obj, name, dist)
    path = os.path.join(out_dir, f"{seg.name}.png")
    verdict = (f"pelvis inside the footprint of {hit[1]}" if hit else
               f"pelvis NOT inside any placed object (nearest: {nearest[1]}, {nearest[2]:.2f} m)" if nearest
               else "no object placed at that frame")
    title = f"{seg.name} in {room_name}\nframe {int(local[row])} ({why}, t = {row / fps:.2f} s): {verdict}"
    highlight = (hit[0] if hit else nearest[0] if nearest else None)
    write_segment_top_view(path, mesh, objects, pelvis, row, title,
                           highlight=highlight.instance_id if highlight is not None else None,
                           frame_label=str(int(local[row])))
    return f"{path}: frame {int(local[row])} ({why}): {verdict}"


def _footprint_test(pose: np.ndarray, vertices: np.ndarray, point: np.ndarray) -> tuple[bool, float]:
    """(whether `point` lies over the object's local x-z bounding box, ground distance to the box), in
    the object's own frame: pose (4, 4) object-to-world, vertices (V, 3) in object coordinates."""
    p = np.linalg.solve(pose, np.append(point, 1.0))[:3]
    lo, hi = vertices.min(0), vertices.max(0)
    gap = np.maximum(np.maximum(lo - p, p - hi), 0.0)[[0, 2]]
    return bool(not gap.any()), float(np.linalg.norm(gap))
