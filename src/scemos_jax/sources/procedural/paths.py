"""Collision-free walking paths: A* on the room's free-space grid, shortcut and smoothed, then
turned into alternating footsteps."""

from __future__ import annotations

import heapq

import numpy as np

from scemos_jax.skeleton import yaw_left
from scemos_jax.sources.procedural.character import Character
from scemos_jax.sources.procedural.locomotion import Step
from scemos_jax.sources.procedural.motion_curves import nearest_angle

COARSE = 2                       # plan on cells of COARSE x COARSE fine cells (0.10 m for the 0.05 m grid)
MAX_STEP_TURN = np.radians(45)   # turn a walking step adds to the feet
BLEND_TURN = np.radians(100)     # most of a turn spread over the first or last steps; more is turned on the spot


class NoPath(Exception):
    """No walkable route between two spots of a room."""


def _coarse(free: np.ndarray) -> np.ndarray:
    nx, nz = (free.shape[0] // COARSE) * COARSE, (free.shape[1] // COARSE) * COARSE
    f = free[:nx, :nz].reshape(nx // COARSE, COARSE, nz // COARSE, COARSE)
    return f.all(axis=(1, 3))


def _nearest_free(coarse: np.ndarray, ij: tuple) -> tuple:
    cells = np.argwhere(coarse)
    if len(cells) == 0:
        raise NoPath("the room has no free cell")
    d = np.sum((cells - np.asarray(ij)) ** 2, axis=1)
    return tuple(int(v) for v in cells[int(np.argmin(d))])


def astar(coarse: np.ndarray, start: tuple, goal: tuple) -> list:
    """8-connected A* on a bool grid; returns the cell list from start to goal (both included)."""
    nx, nz = coarse.shape
    moves = [(1, 0, 1.0), (-1, 0, 1.0), (0, 1, 1.0), (0, -1, 1.0),
             (1, 1, 2 ** 0.5), (1, -1, 2 ** 0.5), (-1, 1, 2 ** 0.5), (-1, -1, 2 ** 0.5)]
    g = {start: 0.0}
    came = {}
    heap = [(0.0, start)]
    while heap:
        _, cur = heapq.heappop(heap)
        if cur == goal:
            out = [cur]
            while cur in came:
                cur = came[cur]
                out.append(cur)
            return out[::-1]
        gc = g[cur]
        for di, dj, c in moves:
            nb = (cur[0] + di, cur[1] + dj)
            if not (0 <= nb[0] < nx and 0 <= nb[1] < nz) or not coarse[nb]:
                continue
            if di and dj and not (coarse[cur[0] + di, cur[1]] and coarse[cur[0], cur[1] + dj]):
                continue  # no corner cutting
            ng = gc + c
            if ng < g.get(nb, np.inf):
                g[nb] = ng
                came[nb] = cur
                h = ((goal[0] - nb[0]) ** 2 + (goal[1] - nb[1]) ** 2) ** 0.5
                heapq.heappush(heap, (ng + h, nb))
    raise NoPath(f"no route from cell {start} to {goal}")


def _visible(grid, a: np.ndarray, b: np.ndarray) -> bool:
    n = int(np.ceil(np.linalg.norm(b - a) / (grid.cell * 0.5))) + 2
    pts = a + (b - a) * np.linspace(0, 1, n)[:, None]
    return bool(grid.is_free(pts).all())


def _resample(poly: np.ndarray, spacing: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, int(np.ceil(s[-1] / spacing)) + 1)
    q = np.linspace(0, s[-1], n)
    return np.stack([np.interp(q, s, poly[:, 0]), np.interp(q, s, poly[:, 1])], 1)


def plan_path(grid, start_xz, goal_xz) -> np.ndarray:
    """A smooth collision-free polyline (K, 2) from start to goal, points ~5 cm apart.

    Start and goal may lie off the free grid (next to furniture): they are joined in a straight
    line to the nearest free cell. Raises NoPath when the two are not connected.
    """
    start_xz, goal_xz = np.asarray(start_xz, np.float64), np.asarray(goal_xz, np.float64)
    coarse = _coarse(grid.free)
    cell = grid.cell * COARSE

    def to_c(p):
        ij = (int(np.floor((p[0] - grid.origin[0]) / cell)), int(np.floor((p[1] - grid.origin[1]) / cell)))
        ok = 0 <= ij[0] < coarse.shape[0] and 0 <= ij[1] < coarse.shape[1] and coarse[ij]
        return ij if ok else _nearest_free(coarse, ij)

    cells = astar(coarse, to_c(start_xz), to_c(goal_xz))
    pts = np.asarray(grid.origin) + (np.asarray(cells, np.float64) + 0.5) * cell
    # String pulling: keep only the corners needed for line of sight through free cells.
    pulled, i = [pts[0]], 0
    while i < len(pts) - 1:
        j = len(pts) - 1
        while j > i + 1 and not _visible(grid, pts[i], pts[j]):
            j -= 1
        pulled.append(pts[j])
        i = j
    corners = np.concatenate([start_xz[None], np.asarray(pulled), goal_xz[None]])
    corners = corners[np.r_[True, np.linalg.norm(np.diff(corners, axis=0), axis=1) > 1e-6]]
    smooth_path = _chaikin(corners, 3)
    mid = smooth_path[1:-1]
    if len(mid) and not grid.is_free(_resample(mid, grid.cell)).all():
        smooth_path = corners                      # smoothing cut a corner: keep the straight legs
    return _resample(smooth_path, 0.05)


def _chaikin(poly: np.ndarray, iterations: int) -> np.ndarray:
    """Corner cutting that keeps both end points."""
    for _ in range(iterations):
        if len(poly) < 3:
            return poly
        q = 0.75 * poly[:-1] + 0.25 * poly[1:]
        r = 0.25 * poly[:-1] + 0.75 * poly[1:]
        mid = np.stack([q, r], 1).reshape(-1, 2)[1:-1]
        poly = np.concatenate([poly[:1], mid, poly[-1:]])
    return poly


def path_steps(char: Character, path: np.ndarray, feet: list[dict], surface_height,
               start_yaw: float | None = None, end_yaw: float | None = None) -> list[Step]:
    """Alternating footsteps along a path (K, 2), starting from the planted `feet` and ending
    with both feet side by side at the path's end.

    The first step is half a step and the last one closes the feet, so the walk speeds up and
    slows down over one step. Feet point along the path, except that a turn from `start_yaw` (the
    body's facing) into the path and from the path into `end_yaw` is spread over the first and
    last steps, MAX_STEP_TURN per step and at most BLEND_TURN each (the caller turns on the spot
    what is left).
    surface_height maps (N, 2) x, z to (N,) surface y (the ground under each footstep).
    """
    path = path[np.r_[True, np.linalg.norm(np.diff(path, axis=0), axis=1) > 1e-9]]   # no repeated points
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(s[-1])
    if total < 0.05 or len(path) < 2:
        return []
    tang = np.gradient(path, s, axis=0)
    yaw_at = np.unwrap(np.arctan2(tang[:, 0], tang[:, 1]))
    n = int(np.ceil(total / char.step_length + 0.5))     # steps before the closing one
    spacing = total / (n - 0.5)
    first_dir = path[min(len(path) - 1, 4)] - path[0]
    # Lead with the foot that is behind along the first direction; if level, the right one.
    behind = [float(np.dot(f["xz"] - path[0], first_dir)) for f in feet]
    side = 0 if behind[0] < behind[1] - 0.02 else 1
    q = np.r_[(np.arange(1, n + 1) - 0.5) * spacing, total]       # arc length of each step, closing last
    yaw = np.interp(q, s, yaw_at)
    yaw[-1] = yaw[-2]
    k = np.arange(1, len(q) + 1)
    if start_yaw is not None:
        yaw = yaw + blend_turn(_clip_turn(nearest_angle(start_yaw, yaw[0]) - yaw[0]), k)
    if end_yaw is not None:
        # The closing pair both face the end: the body stands square.
        yaw = yaw + blend_turn(_clip_turn(nearest_angle(end_yaw, yaw[-1]) - yaw[-1]), np.maximum(k[::-1] - 2, 0))
    steps = []
    for k in range(len(q)):
        p = np.array([np.interp(q[k], s, path[:, 0]), np.interp(q[k], s, path[:, 1])])
        xz = p + (1.0 if side == 0 else -1.0) * char.foot_width / 2 * yaw_left(yaw[k])
        steps.append(Step(side, tuple(xz), float(surface_height(xz[None])[0]), float(yaw[k])))
        side = 1 - side
    return steps


def _clip_turn(delta: float) -> float:
    return float(np.clip(delta, -BLEND_TURN, BLEND_TURN))


def blend_turn(delta: float, k: np.ndarray) -> np.ndarray:
    """Yaw offsets from the path of steps `k` steps away from a facing `delta` (rad) off it:
    each step turns MAX_STEP_TURN further towards the path."""
    return np.sign(delta) * np.maximum(abs(delta) - np.asarray(k) * MAX_STEP_TURN, 0.0)
