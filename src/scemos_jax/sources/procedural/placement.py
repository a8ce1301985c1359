"""Furniture placement: which pieces a room gets and where they go, without overlap and with walkways.

Rules: footprints keep a walkway of >= WALKWAY between any two pieces and between a free-standing
piece and the walls; wall pieces stand WALL_GAP off a wall, facing into the room; every approach
("front") spot keeps a standing body's clearance from all later pieces; after each piece the free
grid must keep >= MIN_MAIN_FRACTION of its cells in one connected region that holds every front spot.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from scemos_jax.rotations import wrap_angle, yaw_to_matrix

from .colors import MAX_INSTANCES_PER_CATEGORY
from .free_space import ClearanceField
from .furniture import BUILDERS, Piece, local_to_world
from .room_box import Box, footprint_sdf
from .room_geometry import points_in_polygon, rect_quad, rects_overlap
from .room_shape import inward_normal

WALKWAY = 0.60           # m between pieces (and free-standing pieces and walls)
WALL_GAP = 0.01          # m between a wall piece's back and its wall
FRONT_RESERVE = 0.35     # m: no later footprint may come this close to a chosen front spot
MIN_MAIN_FRACTION = 0.95
TRIES_PER_PIECE = 60
PLACE_ORDER = ("bed", "sofa", "shelf", "cabinet", "platform", "table", "armchair", "chair", "stool")


@dataclasses.dataclass
class Placed:
    """A piece in the room: its pose, world boxes, approach spot and world-frame affordance dict."""

    piece: Piece
    instance_id: int
    center_xz: np.ndarray
    yaw: float
    boxes: list
    front_xz: np.ndarray | None
    affordance: dict | None


def choose_plan(rng: np.random.Generator, floor_area: float) -> list[str]:
    """Categories to place (with repeats), largest first; about one piece per 3 m^2 of floor."""
    counts = {
        "bed": int(rng.random() < 0.8), "sofa": int(rng.random() < 0.8),
        "armchair": int(rng.integers(0, 3)), "chair": int(rng.integers(0, 3)),
        "table": int(rng.integers(1, 3)), "stool": int(rng.integers(0, 3)),
        "cabinet": int(rng.integers(0, 3)), "shelf": int(rng.integers(0, 2)),
        "platform": int(rng.integers(1, 3)),
    }
    if counts["armchair"] + counts["chair"] + counts["sofa"] + counts["stool"] == 0:
        counts["armchair"] = 1   # every room has something to sit on
    plan = [c for c in PLACE_ORDER for _ in range(min(counts[c], MAX_INSTANCES_PER_CATEGORY))]
    budget = max(4, int(floor_area / 3.0))
    while len(plan) > budget:
        # Drop a random repeat first, so categories survive in small rooms.
        dup = [i for i, c in enumerate(plan) if plan.count(c) > 1]
        pool = dup if dup else [i for i, c in enumerate(plan) if c not in ("platform",)]
        plan.pop(int(rng.choice(pool)))
    return plan


def piece_boxes(piece: Piece, center_xz, yaw: float, instance_id: int) -> list[Box]:
    r = yaw_to_matrix(yaw)
    out = []
    for p in piece.parts:
        c = np.array([center_xz[0], 0.0, center_xz[1]]) + r @ np.asarray(p.center, float)
        out.append(Box(c, np.asarray(p.half, float), yaw, instance_id))
    return out


class Placer:
    """Places pieces one by one into a room outline with walls."""

    def __init__(self, polygon: np.ndarray, walls: list[Box], field: ClearanceField):
        self.polygon = polygon
        self.walls = walls
        self.wall_quads = [w.footprint() for w in walls]
        self.field = field
        self.placed: list[Placed] = []
        self.fronts: list[np.ndarray] = []
        edges = [(k, float(np.linalg.norm(polygon[(k + 1) % len(polygon)] - polygon[k]))) for k in range(len(polygon))]
        self.edges = edges

    def _pose_at_wall(self, rng, piece: Piece):
        lengths = np.array([l for _, l in self.edges])
        ok = lengths >= 2 * piece.half_w + 0.05
        if not ok.any():
            return None
        p = np.where(ok, lengths, 0.0)
        k = int(rng.choice(len(lengths), p=p / p.sum()))
        a, b = self.polygon[k], self.polygon[(k + 1) % len(self.polygon)]
        e = (b - a) / lengths[k]
        n_in = inward_normal(self.polygon, k)
        s = rng.uniform(piece.half_w + 0.02, lengths[k] - piece.half_w - 0.02)
        center = a + e * s + n_in * (piece.half_d + WALL_GAP)
        return center, math.atan2(n_in[0], n_in[1])

    def _pose_free(self, rng, piece: Piece):
        lo, hi = self.polygon.min(0), self.polygon.max(0)
        center = rng.uniform(lo, hi)
        if piece.category in ("table", "platform", "armchair") and rng.random() < 0.7:
            yaw = float(rng.integers(4)) * math.pi / 2 # axis-aligned, like most rooms
        else:
            yaw = float(rng.uniform(-math.pi, math.pi))
        return center, yaw

    def _footprint_ok(self, piece: Piece, center, yaw) -> bool:
        if not points_in_polygon(np.asarray(center)[None], self.polygon)[0]:
            return False
        wall_margin = 0.0 if piece.at_wall else WALKWAY
        quad_w = rect_quad(center, (piece.half_w + wall_margin, piece.half_d + wall_margin), yaw)
        if any(rects_overlap(quad_w, wq) for wq in self.wall_quads):
            return False
        quad = rect_quad(center, (piece.half_w + WALKWAY / 2, piece.half_d + WALKWAY / 2), yaw)
        for other in self.placed:
            oq = rect_quad(other.center_xz, (other.piece.half_w + WALKWAY / 2, other.piece.half_d + WALKWAY / 2), other.yaw)
            if rects_overlap(quad, oq):
                return False
        if self.fronts:
            d = footprint_sdf(np.array(self.fronts), np.asarray(center)[None],
                              np.array([[piece.half_w, piece.half_d]]), np.array([yaw]))
            if d.min() < FRONT_RESERVE:
                return False
        return True

    def try_place(self, rng, piece: Piece, instance_id: int) -> Placed | None:
        """One attempt at a random pose; the placed piece, or None when the pose breaks a rule."""
        pose = self._pose_at_wall(rng, piece) if piece.at_wall else self._pose_free(rng, piece)
        if pose is None:
            return None
        center, yaw = pose
        if not self._footprint_ok(piece, center, yaw):
            return None
        boxes = piece_boxes(piece, center, yaw, instance_id)
        dist = self.field.with_boxes(boxes)
        grid = self.field.grid(dist)
        labels, best = grid.components()
        if best == 0:
            return None
        main = labels == best
        if main.sum() < MIN_MAIN_FRACTION * grid.free.sum():
            return None

        def in_main(xz):
            i, j = grid.to_cell(np.asarray(xz)[None])
            nx, nz = main.shape
            return 0 <= i[0] < nx and 0 <= j[0] < nz and bool(main[i[0], j[0]])

        if not all(in_main(f) for f in self.fronts):
            return None
        front, aff = None, None
        if piece.affordance is not None:
            options = list(piece.affordance.front_options)
            if piece.category == "stool":
                options = [options[i] for i in rng.permutation(len(options))]
            for u, v, yaw_off in options:
                spot = local_to_world(center, yaw, (u, v))
                if in_main(spot):
                    front, aff = spot, self._affordance_dict(piece, center, yaw, spot, yaw_off)
                    break
            if front is None:
                return None
        placed = Placed(piece, instance_id, np.asarray(center, float), float(yaw), boxes, front, aff)
        self.field.dist = dist
        self.placed.append(placed)
        if front is not None:
            self.fronts.append(front)
        return placed

    @staticmethod
    def _affordance_dict(piece: Piece, center, yaw: float, spot, yaw_off: float) -> dict:
        a = piece.affordance
        c = local_to_world(center, yaw, a.center)
        size = list(a.size) if abs(math.sin(yaw_off)) < 0.5 else [a.size[1], a.size[0]]
        d = {"height": round(float(a.height), 4), "center": [float(c[0]), float(c[1])],
             "size": [float(s) for s in size], "yaw": float(wrap_angle(yaw + a.yaw_offset + yaw_off)),
             "front": [float(spot[0]), float(spot[1])]}
        if a.places:
            d["places"] = [[float(x) for x in local_to_world(center, yaw, p)] for p in a.places]
        return {a.kind: d}


def place_all(rng: np.random.Generator, placer: Placer, plan: list[str]) -> list[Placed]:
    """Place the plan's pieces in order; a piece that finds no valid pose in its tries is left out."""
    next_id = 0
    for category in plan:
        piece = BUILDERS[category](rng)
        for attempt in range(TRIES_PER_PIECE):
            if attempt == TRIES_PER_PIECE // 2:
                piece = BUILDERS[category](rng)   # a fresh size may fit where the first did not
            if placer.try_place(rng, piece, next_id) is not None:
                next_id += 1
                break
    return placer.placed
