"""Triangles of a room: the floor polygon (facing up) and closed boxes (facing out). No ceiling."""

from __future__ import annotations

import numpy as np

from scemos_jax.dataset.types import SceneMesh
from .room_geometry import triangulate_polygon


def _box_template() -> np.ndarray:
    """(12, 3) corner indices of a box (corner bits x, y, z as in Box.corners), wound outward."""
    signs = np.array([[(i & 1) * 2 - 1, (i >> 1 & 1) * 2 - 1, (i >> 2 & 1) * 2 - 1] for i in range(8)], float)
    tris = []
    for axis in range(3):
        for side in (-1, 1):
            quad = [i for i in range(8) if signs[i, axis] == side]
            # Order the face's four corners around its centre, then fan it into two triangles.
            others = [a for a in range(3) if a != axis]
            ang = [np.arctan2(signs[i, others[1]], signs[i, others[0]]) for i in quad]
            quad = [quad[i] for i in np.argsort(ang)]
            for tri in ((quad[0], quad[1], quad[2]), (quad[0], quad[2], quad[3])):
                a, b, c = signs[list(tri)]
                normal = np.cross(b - a, c - a)
                tris.append(tri if normal[axis] * side > 0 else (tri[0], tri[2], tri[1]))
    return np.array(tris, np.int64)


BOX_TRIANGLES = _box_template()


def room_mesh(polygon: np.ndarray, boxes) -> SceneMesh:
    """Floor (instance -1) plus every box's 12 triangles, each face tagged with its box's instance id."""
    floor_v = np.concatenate([polygon[:, :1], np.zeros((len(polygon), 1)), polygon[:, 1:]], axis=1)
    verts = [floor_v]
    faces = [triangulate_polygon(polygon)]
    inst = [np.full(len(faces[0]), -1)]
    offset = len(floor_v)
    for b in boxes:
        verts.append(b.corners())
        faces.append(BOX_TRIANGLES + offset)
        inst.append(np.full(len(BOX_TRIANGLES), b.instance_id))
        offset += 8
    return SceneMesh(vertices=np.concatenate(verts).astype(np.float32),
                     faces=np.concatenate(faces).astype(np.int32),
                     face_instance=np.concatenate(inst).astype(np.int32))
