"""Read a Wavefront OBJ as named parts (one per `o`/`g` statement), which trimesh merges.

Only what scene meshes need: `v` positions, `f` faces (any `v/vt/vn` form, negative indices,
polygons fanned into triangles) and the `o`/`g` names. Materials and texture coordinates are
ignored. Faces before any name belong to the part "".
"""

from __future__ import annotations

import os

import numpy as np

from scemos_jax.errors import DataError


def read_obj_parts(path: str) -> tuple[np.ndarray, np.ndarray, list[str], np.ndarray]:
    """(vertices (V, 3) float64, faces (F, 3) int64, part names [P], face_part (F,) int64) of an OBJ."""
    if not os.path.isfile(path):
        raise DataError(f"{path}: mesh file is missing")
    vertices: list = []
    faces: list = []
    face_part: list = []
    names: list[str] = [""]
    current = 0
    problems: list[str] = []
    with open(path, encoding="utf-8", errors="replace") as f:
        for line_no, line in enumerate(f, 1):
            if line.startswith("v "):
                parts = line.split()
                try:
                    vertices.append((float(parts[1]), float(parts[2]), float(parts[3])))
                except (IndexError, ValueError):
                    problems.append(f"line {line_no}: bad vertex {line.strip()!r}")
            elif line.startswith("f "):
                try:
                    ids = [int(tok.split("/")[0]) for tok in line.split()[1:]]
                except ValueError:
                    problems.append(f"line {line_no}: bad face {line.strip()!r}")
                    continue
                n = len(vertices)
                ids = [i - 1 if i > 0 else n + i for i in ids]
                if len(ids) < 3 or min(ids) < 0 or max(ids) >= n:
                    problems.append(f"line {line_no}: face {line.strip()!r} refers to missing vertices")
                    continue
                for k in range(1, len(ids) - 1):
                    faces.append((ids[0], ids[k], ids[k + 1]))
                    face_part.append(current)
            elif line.startswith(("o ", "g ")):
                name = line[2:].strip()
                if name not in names:
                    names.append(name)
                current = names.index(name)
            if len(problems) >= 20:
                break
    if problems:
        raise DataError(f"{path}: malformed OBJ: " + "; ".join(problems))
    if not faces:
        raise DataError(f"{path}: the OBJ has no faces")
    return (np.asarray(vertices, np.float64), np.asarray(faces, np.int64), names,
            np.asarray(face_part, np.int64))
