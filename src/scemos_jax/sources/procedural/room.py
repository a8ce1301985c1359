"""A procedural room: outline, walls, furniture, triangle mesh, free-space grid and affordances.

    room = make_room(np.random.default_rng(seed), "scene_000")

Deterministic given the generator's state. See docs/synthetic_scenes.md.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from scemos_jax.dataset.types import SceneMesh, SceneObject
from scemos_jax.errors import ScemosError
from .colors import FLOOR_COLOR, WALL_COLOR, assign_shades, instance_name, shade_rgb
from .free_space import CELL, CLEARANCE, ClearanceField, FreeSpaceGrid
from .placement import Placed, Placer, choose_plan, place_all
from .room_box import Box, box_sdf, footprint_sdf, stack_boxes
from .room_geometry import signed_area_xz
from .room_mesh import room_mesh
from .room_shape import WALL_THICKNESS, make_outline, wall_boxes

__all__ = ["Box", "FreeSpaceGrid", "Room", "make_room"]

# the label that datasets and scene.json files on disk carry; kept so one seed gives the same bytes
GENERATOR = "scemos_jax.data.synthetic"
GENERATOR_VERSION = 1
CEILING_CUT = 2.0        # m; surfaces above this are not "underfoot" (matches the height map's ray start)
WALL_HEIGHT_RANGE = (2.4, 2.8)
_SDF_CHUNK = 4096        # points per block, bounding the (N, B) temporaries


@dataclasses.dataclass
class Room:
    """One synthetic room. All lengths in metres, y up, floor at y = 0, no ceiling.

    floor_polygon (K, 2) x, z corners, counter-clockwise seen from above; boxes: every solid
    (furniture parts, instance_id >= 0, and wall slabs, -1); objects: one SceneObject per piece,
    objects[k].instance_id == k; mesh: floor + boxes, face_instance per face; free: the grid of
    standing spots; info: JSON-able description for scene.json's "room".
    """

    scene_id: str
    floor_polygon: np.ndarray
    wall_height: float
    boxes: list
    objects: list
    mesh: SceneMesh
    free: FreeSpaceGrid
    info: dict

    def __post_init__(self):
        self._c, self._h, self._y = stack_boxes(self.boxes)
        self._tops = self._c[:, 1] + self._h[:, 1] if len(self.boxes) else np.zeros(0)

    def sdf(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) world points -> (N,) signed distance (m) to the union of all boxes, negative inside.

        The floor is not a solid; -inf never occurs (a room always has walls).
        """
        p = np.asarray(points, np.float64).reshape(-1, 3)
        out = np.empty(len(p))
        for s in range(0, len(p), _SDF_CHUNK):
            out[s:s + _SDF_CHUNK] = box_sdf(p[s:s + _SDF_CHUNK], self._c, self._h, self._y).min(axis=1)
        return out

    def surface_height(self, xz: np.ndarray) -> np.ndarray:
        """(N, 2) x, z -> (N,) y of the highest box top under each point below CEILING_CUT; 0 on bare floor.

        Walls (taller than the cut) are left out, as the height map's rays start at the cut.
        """
        q = np.asarray(xz, np.float64).reshape(-1, 2)
        keep = self._tops < CEILING_CUT
        out = np.zeros(len(q))
        if not keep.any():
            return out
        c, h, y, tops = self._c[keep], self._h[keep], self._y[keep], self._tops[keep]
        for s in range(0, len(q), _SDF_CHUNK):
            inside = footprint_sdf(q[s:s + _SDF_CHUNK], c[:, [0, 2]], h[:, [0, 2]], y) <= 1e-9
            out[s:s + _SDF_CHUNK] = np.max(np.where(inside, tops[None], 0.0), axis=1)
        return out

    def random_free_spot(self, rng: np.random.Generator) -> np.ndarray:
        """(2,) x, z of a uniformly drawn cell centre in the main connected free region."""
        cells = np.argwhere(self.free.main_component())
        if len(cells) == 0:
            raise ScemosError(f"room {self.scene_id} has no free floor")
        return self.free.to_world(cells[int(rng.integers(len(cells)))])[0]

    def scene_json(self) -> dict:
        """The scene.json document of docs/dataset_format.md: {"id", "objects", "room"}."""
        return {"id": self.scene_id, "objects": [o.to_json() for o in self.objects], "room": self.info}

    def object(self, instance_id: int) -> SceneObject:
        return self.objects[instance_id]

    def objects_with(self, affordance: str) -> list[SceneObject]:
        """Objects that offer `affordance` ("seat", "lie" or "step")."""
        return [o for o in self.objects if affordance in o.affordances]


def _scene_object(p: Placed, shade: str) -> SceneObject:
    corners = np.concatenate([b.corners() for b in p.boxes])
    lo, hi = corners.min(0), corners.max(0)
    return SceneObject(
        instance_id=p.instance_id, label=p.piece.category, name=instance_name(p.piece.category, shade),
        color=shade_rgb(p.piece.category, shade),
        bbox_min=tuple(round(float(v), 5) for v in lo), bbox_max=tuple(round(float(v), 5) for v in hi),
        affordances=p.affordance or {})


def make_room(rng: np.random.Generator, scene_id: str) -> Room:
    """Sample one room (outline, walls, furniture) from `rng`; the same generator state gives the same room."""
    if not isinstance(rng, np.random.Generator):
        raise ScemosError(f"make_room needs a numpy Generator, got {type(rng).__name__}")
    shape, polygon, shape_params = make_outline(rng)
    wall_height = round(float(rng.uniform(*WALL_HEIGHT_RANGE)), 2)
    walls = wall_boxes(polygon, wall_height)
    field = ClearanceField(polygon, CELL, CLEARANCE)
    field.add(walls)
    floor_area = abs(signed_area_xz(polygon))
    placed = place_all(rng, Placer(polygon, walls, field), choose_plan(rng, floor_area))
    shades = assign_shades(rng, [p.piece.category for p in placed])
    objects = [_scene_object(p, s) for p, s in zip(placed, shades)]
    boxes = [b for p in placed for b in p.boxes] + walls
    free = field.grid()
    info = {
        "generator": GENERATOR, "generator_version": GENERATOR_VERSION,
        "shape": shape, **shape_params,
        "polygon": polygon.round(4).tolist(), "floor_area": round(floor_area, 4),
        "wall_height": wall_height, "wall_thickness": WALL_THICKNESS,
        "floor_color": list(FLOOR_COLOR), "wall_color": list(WALL_COLOR),
        "free_grid": free.to_json(),
        "furniture": [{"instance_id": p.instance_id, "label": p.piece.category,
                       "center": [float(p.center_xz[0]), float(p.center_xz[1])], "yaw": p.yaw,
                       "at_wall": p.piece.at_wall, **p.piece.params} for p in placed],
        "boxes": [b.to_json() for b in boxes],
    }
    return Room(scene_id=scene_id, floor_polygon=polygon, wall_height=wall_height, boxes=boxes,
                objects=objects, mesh=room_mesh(polygon, boxes), free=free, info=info)
