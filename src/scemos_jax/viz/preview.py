"""Render a motion in its scene as a two-panel video: a true top view and a 3/4 perspective view.

`MotionFigure` draws plain arrays (world joints, annotations, an optional scene);
`render_motion_video` writes its frames as a video, `render_motion_strip` a few of them as one PNG;
`render_sequence_preview` reads a dataset sequence and calls the first.
"""

from __future__ import annotations

import os
from typing import Optional, Sequence as Seq

import numpy as np
from tqdm import tqdm

from scemos_jax.dataset.types import Annotation, SceneMesh, SceneObject
from scemos_jax.errors import ScemosError
from scemos_jax.io_utils import atomic_path
from scemos_jax.viz.scene_drawing import draw_floor_grid, draw_scene_3d, draw_scene_top, set_3d_limits
from scemos_jax.viz.skeleton_drawing import Skeleton3D, TopSkeleton
from scemos_jax.viz.video import VideoWriter


def output_frame_indices(num_frames: int, src_fps: float, out_fps: float,
                         max_seconds: Optional[float] = None) -> np.ndarray:
    """Source frame index for each output frame: time k/out_fps -> nearest source frame.

    Covers source frames [0, num_frames) (or the first `max_seconds` of them) at `out_fps`.
    """
    if num_frames < 1 or not src_fps > 0 or not out_fps > 0:
        raise ScemosError(f"cannot resample {num_frames} frames from {src_fps} fps to {out_fps} fps")
    last = num_frames - 1
    if max_seconds is not None:
        last = min(last, int(np.floor(max_seconds * src_fps + 1e-9)))
    n_out = int(np.floor(last / src_fps * out_fps + 1e-9)) + 1
    return np.minimum(np.rint(np.arange(n_out) * src_fps / out_fps).astype(np.int64), last)


def annotation_text(annotations: Seq[Annotation], frame: int) -> str:
    """The texts active at `frame` ("[action] text", joined by " / "), or "" between annotations."""
    active = [a for a in annotations if a.start <= frame < a.end]
    return "  /  ".join(f"[{a.action}] {a.text}" for a in active)


def _even16(n: int) -> int:
    return max(16, int(round(n / 16.0)) * 16)


class MotionFigure:
    """The two panels of one motion: `frame(i)` draws source frame i and returns its RGB pixels.

    Left panel: top view (x right, z down) with the objects' footprints, labels and the root path
    (dashed: all of it, green: travelled so far). Right panel: 3/4 view with the shaded scene, a
    floor grid and the skeleton. The title shows the annotation active at the frame.
    """

    def __init__(self, joints: np.ndarray, fps: float, *, mesh: Optional[SceneMesh] = None,
                 objects: Seq[SceneObject] = (), annotations: Seq[Annotation] = (), caption: str = "",
                 size: tuple[int, int] = (1280, 640), elev: float = 28.0, azim: float = -55.0):
        # An Agg canvas of our own: no pyplot global state, no display needed.
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the "3d" projection)

        joints = np.asarray(joints, dtype=np.float64)
        if joints.ndim != 3 or joints.shape[1:] != (22, 3) or len(joints) == 0:
            raise ScemosError(f"joints must have shape (T, 22, 3), got {joints.shape}")
        self.joints, self.fps, self.annotations, self.caption = joints, float(fps), annotations, caption
        self.size = (_even16(size[0]), _even16(size[1]))
        dpi = 100.0
        scale = min(self.size[0] / 1280.0, self.size[1] / 640.0)
        font = max(4.0, 9.0 * scale)
        fig = self.fig = Figure(figsize=(self.size[0] / dpi, self.size[1] / dpi), dpi=dpi)
        FigureCanvasAgg(fig)
        ax_top = fig.add_axes([0.05, 0.08, 0.42, 0.78])
        ax_3d = fig.add_axes([0.50, 0.02, 0.50, 0.88], projection="3d")
        ax_3d.computed_zorder = False  # the skeleton stays visible in front of the furniture
        root = self.root = joints[:, 0]
        if mesh is not None:
            draw_scene_top(ax_top, mesh, objects, fontsize=font * 0.8)
            lo, hi = np.asarray(mesh.vertices).min(0), np.asarray(mesh.vertices).max(0)
            draw_scene_3d(ax_3d, mesh, objects)
        else:
            lo, hi = joints.reshape(-1, 3).min(0) - 1.0, joints.reshape(-1, 3).max(0) + 1.0
            ax_top.set_xlim(lo[0], hi[0])
            ax_top.set_ylim(hi[2], lo[2])
            ax_top.set_aspect("equal")
        lo = np.minimum(lo, joints.reshape(-1, 3).min(0) - 0.2)
        hi = np.maximum(hi, joints.reshape(-1, 3).max(0) + 0.2)
        lo[1], hi[1] = min(lo[1], 0.0), max(hi[1], 2.0)
        ax_top.plot(root[:, 0], root[:, 2], color="0.4", lw=1.0, ls="--", zorder=3)
        self.travelled = ax_top.plot([], [], color="#2ca02c", lw=1.8, zorder=4)[0]
        ax_top.plot(root[0, 0], root[0, 2], "o", color="#2ca02c", ms=4, zorder=4)
        ax_top.set_title("top view (x right, z down)", fontsize=font)
        ax_top.tick_params(labelsize=font * 0.8)
        ax_top.xaxis.label.set_size(font * 0.8)
        ax_top.yaxis.label.set_size(font * 0.8)
        draw_floor_grid(ax_3d, lo, hi)
        set_3d_limits(ax_3d, lo, hi, zoom=1.05)
        ax_3d.view_init(elev=elev, azim=azim)
        ax_3d.set_axis_off()
        self.top = TopSkeleton(ax_top, linewidth=1.5 * scale + 0.5)
        self.sk3 = Skeleton3D(ax_3d, linewidth=2.0 * scale + 0.5)
        self.title = fig.text(0.5, 0.965, "", ha="center", va="center", fontsize=font * 1.25, weight="bold")
        self.status = fig.text(0.5, 0.915, "", ha="center", va="center", fontsize=font, color="0.3")

    def frame(self, i: int) -> np.ndarray:
        """(H, W, 3) uint8: the figure at source frame i."""
        j = self.joints
        self.top.update(j[i])
        self.sk3.update(j[i])
        self.travelled.set_data(self.root[:i + 1, 0], self.root[:i + 1, 2])
        self.title.set_text(annotation_text(self.annotations, int(i)) or " ")
        self.status.set_text(f"{self.caption}   t = {i / self.fps:5.2f} s / {(len(j) - 1) / self.fps:.2f} s"
                             f"   frame {i}/{len(j) - 1}")
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()


def render_motion_video(joints: np.ndarray, fps: float, out_path: str, *, out_fps: float = 30.0,
                        max_seconds: Optional[float] = None, progress: bool = True, **figure) -> dict:
    """Write `out_path` (.mp4 or .gif) showing `joints` (T, 22, 3) world metres at `fps` frames/s;
    `figure`: MotionFigure's keywords (mesh, objects, annotations, caption, size, elev, azim).
    Returns {"path", "frames", "fps", "size"}."""
    fig = MotionFigure(joints, fps, **figure)
    idx = output_frame_indices(len(fig.joints), fps, out_fps, max_seconds)
    with VideoWriter(out_path, out_fps) as video:
        for i in tqdm(idx, desc=f"preview {os.path.basename(out_path)}", unit="frame", disable=not progress):
            video.append(fig.frame(int(i)))
    return {"path": os.path.abspath(out_path), "frames": int(len(idx)), "fps": float(out_fps),
            "size": list(fig.size)}


def render_motion_strip(joints: np.ndarray, fps: float, out_path: str, *, seconds: Seq[float] | None = None,
                        count: int = 4, columns: int = 2, **figure) -> dict:
    """Write `out_path` (.png): the figure at `seconds` (default: `count` times evenly from the first
    frame to the last) tiled `columns` per row, for a page that cannot play a video.
    Returns {"path", "frames": the source frames shown}."""
    from matplotlib.image import imsave

    fig = MotionFigure(joints, fps, **figure)
    last = len(fig.joints) - 1
    if seconds is None:
        frames = np.rint(np.linspace(0, last, max(1, int(count)))).astype(int)
    else:
        frames = np.array([min(last, max(0, int(round(t * fps)))) for t in seconds], int)
    if len(frames) == 0 or columns < 1:
        raise ScemosError(f"{out_path}: a strip needs at least one frame and one column")
    tiles = [fig.frame(int(i)) for i in frames]
    blank = np.full_like(tiles[0], 255)
    tiles += [blank] * (-len(tiles) % columns)
    grid = np.concatenate([np.concatenate(tiles[r:r + columns], axis=1) for r in range(0, len(tiles), columns)])
    with atomic_path(out_path, suffix=".png") as tmp:
        imsave(tmp, grid, format="png")
    return {"path": os.path.abspath(out_path), "frames": [int(i) for i in frames]}


def render_sequence_preview(dataset, seq_id: str, out_path: str, **kwargs) -> dict:
    """Render sequence `seq_id` of an opened dataset in its scene; kwargs go to render_motion_video."""
    seq = dataset.sequence(seq_id)
    scene = dataset.scene(seq.scene_id)
    caption = f"{seq.id} in {scene.id} ({scene.split}), {seq.fps:g} fps"
    return render_motion_video(np.asarray(seq.joints), seq.fps, out_path, mesh=scene.raw, objects=scene.objects,
                               annotations=seq.annotations, caption=caption, **kwargs)
