"""Per-face RGB colours of a scene for the BEV render, and the colour reserved for the start marker.

Sources, in order: the trimesh's own face (or vertex) colours; else the dataset objects' colours
(by each face's instance id); else a fixed label → colour table; room structure (instance −1) is
light grey. No object may look like the marker: colours close to magenta are pulled away from it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import trimesh

# Pure magenta, emitted (not shaded) by the start marker; no object uses it.
MARKER_RGB = (1.0, 0.0, 1.0)
ROOM_RGB = (0.78, 0.78, 0.76)
UNKNOWN_RGB = (0.55, 0.55, 0.55)

# Fixed colours for object labels (TRUMANS and synthetic categories); unknown labels get UNKNOWN_RGB.
LABEL_COLORS = {
    "floor": (0.80, 0.78, 0.74), "wall": (0.86, 0.86, 0.84), "room": ROOM_RGB,
    "sofa": (0.20, 0.35, 0.70), "couch": (0.20, 0.35, 0.70), "armchair": (0.55, 0.25, 0.20),
    "chair": (0.85, 0.55, 0.15), "stool": (0.70, 0.60, 0.20), "bench": (0.45, 0.30, 0.15),
    "bed": (0.25, 0.60, 0.35), "table": (0.50, 0.33, 0.18), "desk": (0.40, 0.28, 0.20),
    "cabinet": (0.35, 0.35, 0.45), "shelf": (0.60, 0.45, 0.30), "bookshelf": (0.60, 0.45, 0.30),
    "wardrobe": (0.45, 0.40, 0.55), "step": (0.75, 0.70, 0.20), "stairs": (0.75, 0.70, 0.20),
    "platform": (0.75, 0.70, 0.20), "box": (0.65, 0.50, 0.30), "obstacle": (0.15, 0.55, 0.60),
    "plant": (0.20, 0.55, 0.20), "lamp": (0.90, 0.85, 0.50), "tv": (0.10, 0.10, 0.12),
    "toilet": (0.92, 0.92, 0.95), "sink": (0.80, 0.85, 0.90), "door": (0.55, 0.40, 0.25),
    "window": (0.60, 0.75, 0.85), "rug": (0.65, 0.20, 0.30), "carpet": (0.65, 0.20, 0.30),
}


def label_color(label: str) -> tuple:
    return LABEL_COLORS.get(str(label).strip().lower(), UNKNOWN_RGB)


def keep_off_marker(rgb: np.ndarray, min_distance: float = 0.35) -> np.ndarray:
    """Move colours within `min_distance` (RGB, [0, 1]) of MARKER_RGB toward grey; (F, 3) float."""
    rgb = np.asarray(rgb, np.float64).copy()
    d = np.linalg.norm(rgb - np.asarray(MARKER_RGB), axis=-1)
    close = d < min_distance
    # Raising green separates a colour from magenta the fastest.
    rgb[close, 1] = np.maximum(rgb[close, 1], 0.45)
    return rgb


def _trimesh_colors(mesh: trimesh.Trimesh) -> np.ndarray | None:
    visual = mesh.visual
    kind = getattr(visual, "kind", None)
    if kind == "face":
        return np.asarray(visual.face_colors)[:, :3] / 255.0
    if kind == "vertex":
        vc = np.asarray(visual.vertex_colors)[:, :3] / 255.0
        return vc[np.asarray(mesh.faces)].mean(axis=1)
    if kind == "texture":
        try:
            return np.asarray(visual.to_color().vertex_colors)[:, :3][np.asarray(mesh.faces)].mean(axis=1) / 255.0
        except Exception:  # textures that trimesh cannot bake fall back to labels
            return None
    return None


def scene_face_colors(source: Any, mesh: trimesh.Trimesh) -> np.ndarray:
    """(F, 3) float64 colours in [0, 1] for `mesh`, the trimesh of `source` (a trimesh or a dataset Scene)."""
    inner = getattr(source, "mesh", source)
    colors = _trimesh_colors(inner) if isinstance(inner, trimesh.Trimesh) else None
    if colors is None or len(colors) != len(mesh.faces):
        colors = np.tile(np.asarray(ROOM_RGB), (len(mesh.faces), 1))
        face_instance = _face_instance(source)
        objects = getattr(source, "objects", None) or []
        if face_instance is not None and len(face_instance) == len(mesh.faces):
            for obj in objects:
                rgb = getattr(obj, "color", None)
                rgb = tuple(rgb) if rgb is not None and len(rgb) == 3 else label_color(getattr(obj, "label", ""))
                colors[face_instance == getattr(obj, "instance_id", -2)] = rgb
    return keep_off_marker(np.clip(colors, 0.0, 1.0))


def _face_instance(source: Any) -> np.ndarray | None:
    for holder in (source, getattr(source, "mesh", None), getattr(source, "raw", None)):
        fi = getattr(holder, "face_instance", None)
        if fi is not None:
            return np.asarray(fi)
    return None
