"""Write one generated motion: `.npz` (world joints at the output rate), `.bvh`, `.mp4` and, when
asked, `.png` (a strip of four frames, first to last, for pages that cannot play a video).

npz keys: joints (T, 22, 3) float32 metres at `fps`; fps; scene; text (the instructions joined by
" | "); texts (K,) str; seed; spans (K, 2) output frames of each instruction; start (2,); yaw;
bvh_fit_error_mm (mean, max) of the BVH's fixed-bone fit against these joints; goals (c, 2) world
(x, z) metres of the goal a goal-input planner was given at each BEV capture and goal_frames (c,)
the output frame each capture began at (both empty for a planner without a goal input).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from scemos_jax.dataset.types import Annotation, SceneMesh
from scemos_jax.io_utils import atomic_save_npz
from scemos_jax.motion import resample
from scemos_jax.scene.mesh_io import load_mesh
from scemos_jax.viz.bvh import write_bvh


def scene_drawing(scene: Any) -> tuple[SceneMesh, list]:
    """(SceneMesh, objects) for the video: a dataset Scene's own, or a plain mesh's triangles."""
    if hasattr(scene, "raw") and hasattr(scene, "objects"):
        return scene.raw, list(scene.objects)
    mesh = load_mesh(scene)
    return SceneMesh(np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.int32),
                     np.full(len(mesh.faces), -1, np.int32)), []


def write_outputs(motion: Any, out_dir: str, name: str, *, out_fps: float = 30.0, scene: Any = None,
                  video: bool = True, strip: bool = False, video_size: tuple[int, int] = (1280, 640),
                  progress: bool = True) -> dict:
    """Write DIR/name.{npz,bvh[,mp4][,png]}; returns {"npz", "bvh", "mp4", "png", "frames",
    "bvh_fit_error_mm"} (None for what was not written)."""
    os.makedirs(out_dir, exist_ok=True)
    joints = np.asarray(resample(np.asarray(motion.joints, np.float64), motion.fps, out_fps), np.float32)
    ratio = out_fps / motion.fps
    spans = np.asarray([(round(a * ratio), min(round(b * ratio), len(joints))) for a, b in motion.spans], np.int64)
    goal_frames = np.asarray([round(f * ratio) for f in motion.goal_frames], np.int64)
    paths = {k: os.path.join(out_dir, f"{name}.{k}") for k in ("npz", "bvh", "mp4", "png")}
    fit = write_bvh(paths["bvh"], joints, out_fps)
    atomic_save_npz(paths["npz"], {
        "joints": joints, "fps": np.float64(out_fps), "scene": np.str_(motion.scene_id),
        "text": np.str_(" | ".join(motion.texts)), "texts": np.asarray(motion.texts, dtype=np.str_),
        "seed": np.int64(motion.seed), "spans": spans, "start": np.asarray(motion.start, np.float64),
        "yaw": np.float64(motion.yaw), "bvh_fit_error_mm": np.asarray([fit.error_mm["mean"], fit.error_mm["max"]]),
        "goals": np.asarray(motion.goals, np.float64).reshape(-1, 2), "goal_frames": goal_frames})
    paths["mp4"] = paths["mp4"] if video else None
    paths["png"] = paths["png"] if strip else None
    if video or strip:  # the scene is read (a mesh file loaded) only for a picture
        from scemos_jax.viz.preview import render_motion_strip, render_motion_video

        mesh, objects = scene_drawing(scene) if scene is not None else (None, [])
        notes = [Annotation(int(a), int(b), t, "generated") for (a, b), t in zip(spans, motion.texts)]
        figure = dict(mesh=mesh, objects=objects, annotations=notes, size=video_size,
                      caption=f"{motion.scene_id} · seed {motion.seed}")
        if video:
            render_motion_video(joints, out_fps, paths["mp4"], out_fps=out_fps, progress=progress, **figure)
        if strip:
            render_motion_strip(joints, out_fps, paths["png"], **figure)
    return {**paths, "frames": int(len(joints)), "bvh_fit_error_mm": fit.error_mm}
