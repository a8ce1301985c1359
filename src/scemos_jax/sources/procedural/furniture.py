"""Furniture built from boxes, in the piece's own frame.

Local frame of a piece: u along its left, y up, v along its forward (its front faces +v, its back
at -v goes against a wall). Every piece has a rectangular footprint |u| <= half_w, |v| <= half_d
and rests on the floor. Parts never overlap each other (they may touch).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

CATEGORIES = ("sofa", "armchair", "chair", "bed", "table", "stool", "cabinet", "shelf", "platform")
SEAT_CATEGORIES = ("sofa", "armchair", "chair", "stool")
FRONT_GAP = 0.40   # m from a seat's or platform's edge to the spot where one stands before using it


@dataclasses.dataclass
class Part:
    """One box of a piece: centre (u, y, v) and half sizes (hu, hy, hv), metres, local frame."""

    center: tuple
    half: tuple


@dataclasses.dataclass
class Affordance:
    """An affordance in the local frame; `front_options` are (u, v, yaw offset) candidates for the
    approach spot, tried in order; the yaw offset turns the affordance's yaw with the chosen side."""

    kind: str                         # "seat", "lie" or "step"
    height: float                     # m, y of the usable top
    center: tuple                     # (u, v) of the sitting / lying / standing spot
    size: tuple                       # (w, d): extent across and along the affordance's yaw
    yaw_offset: float                 # affordance yaw = piece yaw + this
    front_options: list
    places: list = dataclasses.field(default_factory=list)   # extra (u, v) sitting spots (sofa)


@dataclasses.dataclass
class Piece:
    """A furniture instance before placement."""

    category: str
    half_w: float
    half_d: float
    parts: list
    affordance: Affordance | None
    at_wall: bool                     # its back goes against a wall
    params: dict                      # JSON-able sizes and heights, for scene.json


def _u(rng, lo, hi) -> float:
    return round(float(rng.uniform(lo, hi)), 3)


def _legs(half_w, half_d, leg, height, inset=0.0) -> list:
    """Four square legs of side `leg` from the floor to `height` at the footprint's corners."""
    out = []
    for su in (-1, 1):
        for sv in (-1, 1):
            out.append(Part((su * (half_w - inset - leg / 2), height / 2, sv * (half_d - inset - leg / 2)),
                            (leg / 2, height / 2, leg / 2)))
    return out


def _front(half_d: float) -> list:
    return [(0.0, half_d + FRONT_GAP, 0.0)]


def _upholstered(rng, category, w, d, seat_h, n_places) -> Piece:
    """Sofa / armchair: base (the seat) between two arms, a back behind all three."""
    back_t = _u(rng, 0.15, 0.22)
    arm_w = _u(rng, 0.12, 0.22)
    back_h = seat_h + _u(rng, 0.30, 0.45)
    arm_h = seat_h + _u(rng, 0.12, 0.25)
    hw, hd = w / 2, d / 2
    front_d = d - back_t                       # depth of base and arms, in front of the back
    vc = -hd + back_t + front_d / 2
    seat_w = w - 2 * arm_w
    parts = [
        Part((0.0, back_h / 2, -hd + back_t / 2), (hw, back_h / 2, back_t / 2)),
        Part((0.0, seat_h / 2, vc), (seat_w / 2, seat_h / 2, front_d / 2)),
        Part((-hw + arm_w / 2, arm_h / 2, vc), (arm_w / 2, arm_h / 2, front_d / 2)),
        Part((hw - arm_w / 2, arm_h / 2, vc), (arm_w / 2, arm_h / 2, front_d / 2)),
    ]
    places = [((k + 0.5) / n_places * seat_w - seat_w / 2, vc) for k in range(n_places)] if n_places > 1 else []
    aff = Affordance("seat", seat_h, (0.0, vc), (seat_w, front_d), 0.0, _front(hd), places)
    return Piece(category, hw, hd, parts, aff, True,
                 {"width": w, "depth": d, "seat_height": seat_h, "back_height": back_h, "arm_height": arm_h})


def sofa(rng) -> Piece:
    w = _u(rng, 1.6, 2.4)
    return _upholstered(rng, "sofa", w, _u(rng, 0.80, 1.00), _u(rng, 0.38, 0.50), 3 if w >= 2.0 else 2)


def armchair(rng) -> Piece:
    piece = _upholstered(rng, "armchair", _u(rng, 0.75, 0.95), _u(rng, 0.75, 0.90), _u(rng, 0.40, 0.52), 1)
    piece.at_wall = bool(rng.random() < 0.6)   # some armchairs stand free in the room
    return piece


def chair(rng) -> Piece:
    """Seat slab on four legs, a back slab standing on the seat's rear edge."""
    w, d, seat_h = _u(rng, 0.44, 0.52), _u(rng, 0.44, 0.52), _u(rng, 0.42, 0.55)
    t, leg, back_t = 0.05, 0.04, 0.05
    back_h = _u(rng, 0.38, 0.50)
    hw, hd = w / 2, d / 2
    parts = [Part((0.0, seat_h - t / 2, 0.0), (hw, t / 2, hd))]
    parts += _legs(hw, hd, leg, seat_h - t)
    parts.append(Part((0.0, seat_h + back_h / 2, -hd + back_t / 2), (hw, back_h / 2, back_t / 2)))
    aff = Affordance("seat", seat_h, (0.0, back_t / 2), (w, d - back_t), 0.0, _front(hd))
    return Piece("chair", hw, hd, parts, aff, bool(rng.random() < 0.5),
                 {"width": w, "depth": d, "seat_height": seat_h, "back_height": back_h})


def stool(rng) -> Piece:
    """A block or a top slab on legs; one can sit facing any side, so every side is a front option."""
    s, h = _u(rng, 0.34, 0.44), _u(rng, 0.38, 0.55)
    hs = s / 2
    if rng.random() < 0.5:
        parts = [Part((0.0, h / 2, 0.0), (hs, h / 2, hs))]
        kind = "block"
    else:
        t = 0.04
        parts = [Part((0.0, h - t / 2, 0.0), (hs, t / 2, hs))] + _legs(hs, hs, 0.04, h - t, inset=0.02)
        kind = "legs"
    g = hs + FRONT_GAP
    fronts = [(0.0, g, 0.0), (g, 0.0, math.pi / 2), (0.0, -g, math.pi), (-g, 0.0, -math.pi / 2)]
    aff = Affordance("seat", h, (0.0, 0.0), (s, s), 0.0, fronts)
    return Piece("stool", hs, hs, parts, aff, False, {"size": s, "seat_height": h, "style": kind})


def bed(rng) -> Piece:
    """Frame with an inset mattress, a headboard against the wall at -v; one lies with the head at -v."""
    w, length, h = _u(rng, 0.95, 1.8), _u(rng, 1.95, 2.2), _u(rng, 0.40, 0.65)
    head_t, mat_t, inset = 0.08, 0.16, 0.03
    head_h = h + _u(rng, 0.35, 0.60)
    hw, hd = w / 2, length / 2
    body_l = length - head_t
    vc = -hd + head_t + body_l / 2
    parts = [
        Part((0.0, head_h / 2, -hd + head_t / 2), (hw, head_h / 2, head_t / 2)),
        Part((0.0, (h - mat_t) / 2, vc), (hw, (h - mat_t) / 2, body_l / 2)),
        Part((0.0, h - mat_t / 2, vc), (hw - inset, mat_t / 2, body_l / 2 - inset)),
    ]
    side = hw + FRONT_GAP
    aff = Affordance("lie", h, (0.0, vc), (w - 2 * inset, body_l - 2 * inset), math.pi,
                     [(side, vc, 0.0), (-side, vc, 0.0), (0.0, hd + FRONT_GAP, 0.0)])
    return Piece("bed", hw, hd, parts, aff, True,
                 {"width": w, "length": length, "height": h, "headboard_height": head_h})


def table(rng) -> Piece:
    """Top slab on four legs: a dining/desk height or a low coffee table."""
    low = rng.random() < 0.35
    w, d = (_u(rng, 0.8, 1.2), _u(rng, 0.5, 0.7)) if low else (_u(rng, 0.9, 1.6), _u(rng, 0.7, 1.0))
    h = _u(rng, 0.40, 0.48) if low else _u(rng, 0.70, 0.78)
    t, leg = 0.04, 0.05
    parts = [Part((0.0, h - t / 2, 0.0), (w / 2, t / 2, d / 2))] + _legs(w / 2, d / 2, leg, h - t, inset=0.03)
    return Piece("table", w / 2, d / 2, parts, None, False, {"width": w, "depth": d, "height": h})


def cabinet(rng) -> Piece:
    w, d, h = _u(rng, 0.6, 1.4), _u(rng, 0.40, 0.60), _u(rng, 0.75, 1.20)
    return Piece("cabinet", w / 2, d / 2, [Part((0.0, h / 2, 0.0), (w / 2, h / 2, d / 2))], None, True,
                 {"width": w, "depth": d, "height": h})


def shelf(rng) -> Piece:
    """Open bookshelf: two side panels, a back panel and evenly spaced boards between them."""
    w, d, h = _u(rng, 0.8, 1.2), _u(rng, 0.30, 0.40), _u(rng, 1.5, 1.95)
    side, back, board = 0.03, 0.02, 0.025
    n_boards = int(rng.integers(4, 6))
    hw, hd = w / 2, d / 2
    inner_w, inner_d = w - 2 * side, d - back
    parts = [
        Part((-hw + side / 2, h / 2, 0.0), (side / 2, h / 2, hd)),
        Part((hw - side / 2, h / 2, 0.0), (side / 2, h / 2, hd)),
        Part((0.0, h / 2, -hd + back / 2), (inner_w / 2, h / 2, back / 2)),
    ]
    for k in range(n_boards):
        y = board / 2 + k * (h - board) / (n_boards - 1)
        parts.append(Part((0.0, y, -hd + back + inner_d / 2), (inner_w / 2, board / 2, inner_d / 2)))
    return Piece("shelf", hw, hd, parts, None, True, {"width": w, "depth": d, "height": h, "boards": n_boards})


def platform(rng) -> Piece:
    """A block one steps onto from its front (+v) side; the step yaw points from the front spot onto it."""
    w, d = _u(rng, 0.8, 1.4), _u(rng, 0.8, 1.4)
    h = float(rng.choice([0.10, 0.15, 0.20, 0.25, 0.30]))
    aff = Affordance("step", h, (0.0, 0.0), (w, d), math.pi, _front(d / 2))
    return Piece("platform", w / 2, d / 2, [Part((0.0, h / 2, 0.0), (w / 2, h / 2, d / 2))], aff,
                 bool(rng.random() < 0.5), {"width": w, "depth": d, "height": h})


BUILDERS = {"sofa": sofa, "armchair": armchair, "chair": chair, "bed": bed, "table": table,
            "stool": stool, "cabinet": cabinet, "shelf": shelf, "platform": platform}


def local_to_world(center_xz, yaw: float, uv) -> np.ndarray:
    """(.., 2) local (u, v) -> world (x, z) for a piece at `center_xz` with `yaw`."""
    c, s = math.cos(yaw), math.sin(yaw)
    uv = np.asarray(uv, np.float64)
    u, v = uv[..., 0], uv[..., 1]
    return np.stack([center_xz[0] + u * c + v * s, center_xz[1] - u * s + v * c], axis=-1)
