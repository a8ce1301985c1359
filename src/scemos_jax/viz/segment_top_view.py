"""One still top view of a motion segment in its scene (PNG): the scene, the pelvis path, one marked frame.

Used by `scemos import-trumans --preview` to check a release by eye: the room and its objects
placed at the marked frame, the pelvis path over the whole segment and the pelvis at that frame
(for a sit action, it should lie on the seat of the chair placed from the release's object poses).
"""

from __future__ import annotations

from typing import Optional, Sequence as Seq

import numpy as np

from scemos_jax.dataset.types import SceneMesh, SceneObject
from scemos_jax.io_utils import atomic_path
from scemos_jax.viz.scene_drawing import draw_scene_top


def write_segment_top_view(path: str, mesh: SceneMesh, objects: Seq[SceneObject], pelvis: np.ndarray,
                           frame: int, title: str, highlight: Optional[int] = None, frame_label: Optional[str] = None,
                           size_px: int = 800) -> str:
    """Write `path` (.png): top view (x right, z down) of `mesh`, the pelvis path (T, 3) metres and
    the pelvis at row `frame` (named `frame_label` in the legend); the object with instance id
    `highlight` is outlined by its box. Returns the path."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    pelvis = np.asarray(pelvis, np.float64)
    fig = Figure(figsize=(size_px / 100, size_px / 100), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_axes([0.1, 0.08, 0.85, 0.82])
    draw_scene_top(ax, mesh, objects, fontsize=7)
    for o in objects:
        if o.instance_id == highlight:
            x0, z0, x1, z1 = o.bbox_min[0], o.bbox_min[2], o.bbox_max[0], o.bbox_max[2]
            ax.plot([x0, x1, x1, x0, x0], [z0, z0, z1, z1, z0], color="#d62728", lw=1.2, zorder=6)
    ax.plot(pelvis[:, 0], pelvis[:, 2], color="#1f77b4", lw=1.2, zorder=7, label="pelvis path")
    ax.plot(pelvis[0, 0], pelvis[0, 2], "o", color="#1f77b4", ms=4, zorder=7)
    ax.plot(pelvis[frame, 0], pelvis[frame, 2], "x", color="#d62728", ms=10, mew=2.5, zorder=8,
            label=f"pelvis at frame {frame_label or frame} ({pelvis[frame, 1]:.2f} m high)")
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title(title, fontsize=8)
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png")
    return path
