"""Draw a scene (mesh + objects) on matplotlib axes: footprints in a top view, shaded triangles in 3D.

Inputs are the dataset's raw arrays (`SceneMesh`: vertices (V, 3) metres y up, faces (F, 3),
face_instance (F,), -1 for the room) and its `SceneObject`s (colours in [0, 1]).
"""

from __future__ import annotations

import numpy as np
from matplotlib.collections import PolyCollection
from matplotlib.patheffects import withStroke

from scemos_jax.viz.skeleton_drawing import to_plot3d

FLOOR_COLOR = (0.93, 0.93, 0.91)
WALL_COLOR = (0.35, 0.35, 0.35)
# Faces whose normal has at least this y component count as horizontal (seen in the top view).
_UPWARD = 0.3
# Direction the 3D view's light comes from (world, y up): above, front-left.
_LIGHT = np.array([0.4, 1.0, 0.6]) / np.linalg.norm([0.4, 1.0, 0.6])


def triangle_normals(tri: np.ndarray) -> np.ndarray:
    """(F, 3) unit normals of triangles (F, 3, 3) (zero for degenerate ones)."""
    tri = np.asarray(tri, np.float64)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3) unit normals (zero for degenerate faces)."""
    return triangle_normals(vertices[faces])


def scene_bounds(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) corners (3,) of the scene, metres."""
    return vertices.min(axis=0), vertices.max(axis=0)


def draw_scene_top(ax, raw, objects, labels: bool = True, fontsize: float = 7.0) -> None:
    """Top view: floor light, wall tops dark, each object's horizontal surfaces in its colour, labelled.

    The axes show world x to the right and world z DOWN (a true top view); this function sets the
    limits to the scene's bounds and inverts the y axis.
    """
    v, f, inst = np.asarray(raw.vertices), np.asarray(raw.faces), np.asarray(raw.face_instance)
    n = face_normals(v, f)
    # Either face orientation counts: meshes from elsewhere are not always consistently wound.
    flat = np.abs(n[:, 1]) >= _UPWARD
    tri_xz = v[f][:, :, [0, 2]]
    height = v[f][:, :, 1].mean(axis=1)
    lo, hi = scene_bounds(v)
    room = flat & (inst < 0)
    floor = room & (height <= lo[1] + 0.05)
    colors, polys, order = [], [], []
    for mask, color in ((floor, FLOOR_COLOR), (room & ~floor, WALL_COLOR)):
        polys.extend(tri_xz[mask])
        colors.extend([color] * int(mask.sum()))
        order.extend(height[mask] - 1e3 * (color is FLOOR_COLOR))
    by_id = {o.instance_id: o for o in objects}
    obj = flat & (inst >= 0)
    for k in np.flatnonzero(obj):
        o = by_id.get(int(inst[k]))
        polys.append(tri_xz[k])
        colors.append(tuple(o.color) if o is not None else (0.6, 0.6, 0.6))
        order.append(height[k])
    idx = np.argsort(np.asarray(order), kind="stable")  # higher surfaces drawn over lower ones
    ax.add_collection(PolyCollection([polys[i] for i in idx], facecolors=[colors[i] for i in idx],
                                     edgecolors=[colors[i] for i in idx], linewidths=0.3, zorder=1))
    if labels:
        for o in objects:
            cx, cz = (o.bbox_min[0] + o.bbox_max[0]) / 2, (o.bbox_min[2] + o.bbox_max[2]) / 2
            ax.text(cx, cz, o.name or o.label, ha="center", va="center", fontsize=fontsize, zorder=5,
                    color="black", path_effects=[withStroke(linewidth=2, foreground="white")])
    pad = 0.1
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(hi[2] + pad, lo[2] - pad)  # +z down the screen
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")


def shaded_colors(normals: np.ndarray, rgb: np.ndarray) -> np.ndarray:
    """Lambert shading (two-sided, with ambient) of (F, 3) colours by (F, 3) normals."""
    lam = np.abs(normals @ _LIGHT)
    return np.clip(rgb * (0.45 + 0.55 * lam)[:, None], 0.0, 1.0)


def draw_scene_3d(ax, raw, objects, max_faces: int = 8000, walls: bool = False) -> None:
    """3D view: the objects' triangles shaded in their colours (room walls only if `walls`).

    Meshes with more object faces than `max_faces` are drawn as their objects' bounding boxes
    instead, which keeps matplotlib's per-frame redraw fast.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    v, f, inst = np.asarray(raw.vertices), np.asarray(raw.faces), np.asarray(raw.face_instance)
    by_id = {o.instance_id: o for o in objects}
    keep = inst >= 0
    if walls:
        keep |= (inst < 0) & (np.abs(face_normals(v, f)[:, 1]) < _UPWARD)
    if int(keep.sum()) <= max_faces:
        tris = v[f[keep]].astype(np.float64)
        rgb = np.array([by_id[int(i)].color if int(i) in by_id else WALL_COLOR for i in inst[keep]], dtype=float)
    else:
        tris, rgb = _bbox_triangles(objects)
    if len(tris) == 0:
        return
    ax.add_collection3d(Poly3DCollection(to_plot3d(tris), facecolors=shaded_colors(triangle_normals(tris), rgb),
                                         edgecolors=(0, 0, 0, 0.15), linewidths=0.2, zorder=1))


def _bbox_triangles(objects) -> tuple[np.ndarray, np.ndarray]:
    """(12·N, 3, 3) triangles and (12·N, 3) colours of the objects' bounding boxes."""
    quads = ((0, 1, 2, 3), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7))
    tris, rgb = [], []
    for o in objects:
        (x0, y0, z0), (x1, y1, z1) = o.bbox_min, o.bbox_max
        c = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y0, z1], [x0, y0, z1],
                      [x0, y1, z0], [x1, y1, z0], [x1, y1, z1], [x0, y1, z1]], dtype=float)
        for a, b, cc, d in quads:
            tris += [c[[a, b, cc]], c[[a, cc, d]]]
            rgb += [o.color, o.color]
    return np.asarray(tris, dtype=float).reshape(-1, 3, 3), np.asarray(rgb, dtype=float).reshape(-1, 3)


def draw_floor_grid(ax, lo: np.ndarray, hi: np.ndarray, step: float = 0.5, y: float = 0.0) -> None:
    """Grid lines on the floor plane over world x in [lo[0], hi[0]], z in [lo[2], hi[2]] (3D axes)."""
    xs = np.arange(np.floor(lo[0] / step) * step, hi[0] + 1e-9, step)
    zs = np.arange(np.floor(lo[2] / step) * step, hi[2] + 1e-9, step)
    for x in xs:
        p = to_plot3d(np.array([[x, y, zs[0]], [x, y, zs[-1]]]))
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color="0.75", lw=0.5, zorder=0)
    for z in zs:
        p = to_plot3d(np.array([[xs[0], y, z], [xs[-1], y, z]]))
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color="0.75", lw=0.5, zorder=0)


def set_3d_limits(ax, lo: np.ndarray, hi: np.ndarray, zoom: float = 1.0) -> None:
    """Equal-scale 3D axes over the world box [lo, hi] (metres, y up)."""
    plo, phi = to_plot3d(lo), to_plot3d(hi)
    a, b = np.minimum(plo, phi), np.maximum(plo, phi)
    ax.set_xlim(a[0], b[0])
    ax.set_ylim(a[1], b[1])
    ax.set_zlim(a[2], b[2])
    ax.set_box_aspect(tuple(np.maximum(b - a, 1e-3)), zoom=zoom)
