"""Draw the 22-joint skeleton on matplotlib axes: a top view (x right, z down) and a 3D view.

World coordinates are y up; matplotlib's 3D axes are z up, so 3D drawing maps world (x, y, z) to
plot (x, -z, y). That map keeps the handedness (no mirrored room) and, seen from above, shows +x to
the right and +z down the screen, like the true top view.
"""

from __future__ import annotations

import numpy as np

from scemos_jax.motion.heading import body_heading
from scemos_jax.skeleton import PARENTS, yaw_forward

# Bones as (child, parent) pairs, in joint order.
BONES = tuple((j, int(PARENTS[j])) for j in range(1, len(PARENTS)))
LEFT_COLOR, RIGHT_COLOR, CENTER_COLOR = "#d62728", "#1f77b4", "#222222"
_LEFT = {1, 4, 7, 10, 13, 16, 18, 20}
_RIGHT = {2, 5, 8, 11, 14, 17, 19, 21}


def bone_color(child: int) -> str:
    """Left limbs red, right limbs blue, spine and head dark."""
    return LEFT_COLOR if child in _LEFT else RIGHT_COLOR if child in _RIGHT else CENTER_COLOR


def to_plot3d(points: np.ndarray) -> np.ndarray:
    """World (..., 3) y-up points -> matplotlib 3D (..., 3) z-up points: (x, -z, y)."""
    p = np.asarray(points)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def heading(joints: np.ndarray) -> np.ndarray:
    """(22, 3) joints of one frame -> (2,) unit forward (x, z) of the body heading (motion.heading)."""
    return yaw_forward(body_heading(np.asarray(joints)[None])[0])


class TopSkeleton:
    """Skeleton artists on a 2D top-view axes (plot x = world x, plot y = world z, y axis inverted)."""

    def __init__(self, ax, linewidth: float = 2.0, zorder: float = 10):
        self.bones = [ax.plot([], [], color=bone_color(c), lw=linewidth, solid_capstyle="round",
                              zorder=zorder)[0] for c, _ in BONES]
        self.arrow = ax.annotate("", xy=(0, 0), xytext=(0, 0), zorder=zorder + 1,
                                 arrowprops=dict(arrowstyle="-|>", color="black", lw=1.5))

    def update(self, joints: np.ndarray) -> None:
        """joints: (22, 3) world metres."""
        for line, (c, p) in zip(self.bones, BONES):
            line.set_data([joints[p, 0], joints[c, 0]], [joints[p, 2], joints[c, 2]])
        root = joints[0, [0, 2]]
        self.arrow.xy = tuple(root + 0.45 * heading(joints))
        self.arrow.set_position(tuple(root))


class Skeleton3D:
    """Skeleton artists on a matplotlib 3D axes (see `to_plot3d`)."""

    def __init__(self, ax, linewidth: float = 2.5, zorder: float = 10):
        self.bones = [ax.plot([], [], [], color=bone_color(c), lw=linewidth, solid_capstyle="round",
                              zorder=zorder)[0] for c, _ in BONES]
        self.head = ax.plot([], [], [], "o", color=CENTER_COLOR, ms=4 * linewidth / 2.5, zorder=zorder)[0]
        self.shadow = ax.plot([], [], [], color="black", alpha=0.25, lw=linewidth, zorder=zorder - 1)[0]

    def update(self, joints: np.ndarray) -> None:
        """joints: (22, 3) world metres."""
        p = to_plot3d(joints)
        for line, (c, q) in zip(self.bones, BONES):
            line.set_data_3d([p[q, 0], p[c, 0]], [p[q, 1], p[c, 1]], [p[q, 2], p[c, 2]])
        self.head.set_data_3d([p[15, 0]], [p[15, 1]], [p[15, 2]])
        # A ground shadow: the bones projected to the floor help read height and contact.
        seg = np.full((len(BONES) * 3, 3), np.nan)
        for i, (c, q) in enumerate(BONES):
            seg[3 * i], seg[3 * i + 1] = p[q], p[c]
        seg[:, 2] = np.where(np.isnan(seg[:, 2]), np.nan, 0.002)
        self.shadow.set_data_3d(seg[:, 0], seg[:, 1], seg[:, 2])
