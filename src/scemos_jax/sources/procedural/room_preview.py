"""A top-view picture of a room (matplotlib), for docs and for looking at the generator's output."""

from __future__ import annotations

import numpy as np

from scemos_jax.io_utils import atomic_path


def draw_top_view(room, ax) -> None:
    """Draw `room` on a matplotlib axis as a true top view: +x to the right, +z down the screen."""
    from matplotlib.patches import Circle, Polygon

    g = room.free
    nx, nz = g.free.shape
    extent = (g.origin[0], g.origin[0] + nx * g.cell, g.origin[1] + nz * g.cell, g.origin[1])
    ax.imshow(np.where(g.free.T, 0.92, 0.75), cmap="gray", vmin=0, vmax=1, extent=extent,
              interpolation="nearest", origin="upper")
    ax.add_patch(Polygon(room.floor_polygon, closed=True, fill=False, lw=1.0, ec="k"))
    # Draw lower boxes first so a chair's back or a sofa's back reads on top.
    for b in sorted(room.boxes, key=lambda b: b.top):
        color = (0.5, 0.5, 0.5) if b.instance_id < 0 else room.objects[b.instance_id].color
        ax.add_patch(Polygon(b.footprint(), closed=True, fc=color, ec="k", lw=0.4))
    for o in room.objects:
        for kind, a in o.affordances.items():
            c, f = np.array(a["center"]), np.array(a["front"])
            d = np.array([np.sin(a["yaw"]), np.cos(a["yaw"])]) * 0.3
            ax.annotate("", xy=c + d, xytext=c, arrowprops=dict(arrowstyle="->", lw=1.0))
            ax.add_patch(Circle(f, 0.08, fc="white", ec="k", lw=0.5))
            ax.text(c[0], c[1], f"{o.name}\n{kind} {a['height']:.2f}", fontsize=5, ha="center", va="center")
        if not o.affordances:
            c = 0.5 * (np.array(o.bbox_min) + np.array(o.bbox_max))
            ax.text(c[0], c[2], o.name, fontsize=5, ha="center", va="center")
    lo, hi = room.floor_polygon.min(0) - 0.3, room.floor_polygon.max(0) + 0.3
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(hi[1], lo[1])   # z grows downwards: a true top view
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_title(f"{room.scene_id}: {room.info['shape']} {room.info['width']} x {room.info['depth']} m", fontsize=8)


def save_top_views(rooms, path: str, cols: int = 3) -> None:
    """Save a grid of top views as a PNG (written to a temporary name, then renamed)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = (len(rooms) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 5 * rows), squeeze=False)
    for ax, room in zip(axes.ravel(), rooms):
        draw_top_view(room, ax)
    for ax in axes.ravel()[len(rooms):]:
        ax.axis("off")
    fig.tight_layout()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
