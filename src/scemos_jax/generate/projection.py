"""Scene projection: per-joint offsets that take a generated body out of the solids it is in.

The decoder reads a local height map but nothing stops its pose from sinking into the floor or
into the seat it arrives at, and the planner's path can brush furniture; on the validation rooms
two in five generated frames had the capsule body more than 5 cm inside a solid. `project` moves
each frame's body out, in three parts:

0. `seat_offsets`: a body that sits down with nothing under its pelvis (in front of the seat it
   walked to, short of it) slides horizontally onto the nearest surface at seat height below the
   pelvis within SEAT_RADIUS, one offset per seated stretch, faded in and out over SEAT_RAMP frames
   (a sitting-down motion that ends 20–40 cm short of the seat is the commonest near miss);
1. `root_offsets`, the whole body of each frame by one offset, the pose untouched:
   - the body is the capsule body of `body.capsules` (21 capsules, 5 samples each), the scene a
     signed distance field (`scene.sdf.VoxelSDF`, VOXEL metres: coarser than the evaluation's
     2 cm grid, so the projection is not fitted to the metric's own field), closed: everything
     beyond the walls is solid, so a body that crossed a wall is pushed back into the room (in an
     open field the two faces of a thin wall push a leg both ways and the pushes cancel);
   - each of ITERATIONS (25) steps moves every frame by the mean over its penetrating samples of
     (depth × the field's outward gradient there); the offset is capped at MAX_SHIFT;
   - between ROUNDS of steps the offsets are smoothed over time (a Gaussian of SMOOTH_FRAMES) so
     that the body does not jitter; the last round is not smoothed, so what it resolves stays;
   - a seated frame (`seated`) does not move for its shins and feet: lifting a seated body to free
     its feet takes it off its seat. Offsets do not accumulate along the motion, so the path keeps
     its course: a body that walks through a table is pushed out by at most MAX_SHIFT, not rerouted.
2. `leg_fix`: a lower leg still in a solid has its ankle and toe moved out and its knee re-bent
   between the fixed hip and the moved ankle (bone lengths kept).

The result is (T, 22, 3) metres added to the joints.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np
import scipy.ndimage

from scemos_jax.body.capsules import CAPSULE_NAMES, capsule_points
from scemos_jax.kinematics import two_bone_ik
from scemos_jax.skeleton import LEFT_FOOT, LEFT_HIP, PARENTS, PELVIS, RIGHT_FOOT, RIGHT_HIP

VOXEL = 0.04  # m: the projection's field
Y_RANGE = (-0.3 - VOXEL / 2, 2.4)  # voxel centres at ±VOXEL/2 about y = 0, so the floor's surface reads y = 0
ITERATIONS = 25
ROUNDS = 3
MAX_SHIFT = 0.5  # m (validation rooms, colliding frames: open field 0.035; closed 0.013; 1.0 m: 0.0054 but farther than a step)
SMOOTH_FRAMES = 2.0  # Gaussian sigma, frames
SEATED_DROP = 0.55  # m: a pelvis less than this above its lower ankle sits, kneels or lies (standing: ~0.85)
SEAT_RADIUS = 0.5  # m: how far a seated pelvis with nothing under it looks for a seat
SEAT_GAP = 0.3  # m: a seated pelvis farther than this above the surface under it is unsupported
SEAT_BAND = (0.05, 0.45)  # m: a seat lies between these depths below the pelvis ...
SEAT_ABOVE_FEET = 0.15  # m: ... and at least this far above the lower ankle (so not the floor)
SEAT_MARGIN = 0.08  # m: the pelvis lands at least this far inside the seat's edge
SEAT_RAMP = 5  # frames: the slide onto the seat fades in before the seated stretch and out after it
LEG_ITERATIONS = 10
LEGS = ((LEFT_HIP, LEFT_FOOT), (RIGHT_HIP, RIGHT_FOOT))  # (hip, (ankle, toe)); the knee is the ankle's parent
# capsule samples of the lower legs (shins and feet): a seated body does not move for them
_LOWER_LEG = np.repeat([n.endswith(("shin", "foot")) for n in CAPSULE_NAMES], 5)
_CACHE_SIZE = 32


def _outward(sdf, points: np.ndarray) -> np.ndarray:
    """(N, 3) unit gradient of the field at points (N, 3), central differences one voxel wide."""
    grad = np.empty_like(points)
    for axis in range(3):
        step = np.zeros(3)
        step[axis] = sdf.voxel
        grad[:, axis] = sdf(points + step) - sdf(points - step)
    return grad / np.maximum(np.linalg.norm(grad, axis=1, keepdims=True), 1e-9)


def root_offsets(joints: np.ndarray, sdf) -> np.ndarray:
    """(T, 3) float64 metres to add to every joint of each frame of `joints` (T, 22, 3) so that its
    capsule body leaves the solids of `sdf` (a callable field with `.voxel`: scene.sdf.VoxelSDF)."""
    joints = np.asarray(joints, np.float64)
    points, radii = capsule_points(joints)  # (T, P, 3), (P,)
    t, p = points.shape[:2]
    # A seated body whose feet are in the floor is not lifted off its seat for them: leg_fix bends
    # the knees instead.
    counted = ~(seated(joints)[:, None] & _LOWER_LEG[None])
    shift = np.zeros((t, 3))
    for r in range(ROUNDS):
        for _ in range(ITERATIONS):
            moved = (points + shift[:, None]).reshape(-1, 3)
            depth = np.maximum(radii[None] - sdf(moved).reshape(t, p), 0.0) * counted
            inside = depth > 0
            if not inside.any():
                break
            push = depth[..., None] * _outward(sdf, moved).reshape(t, p, 3)
            shift += push.sum(axis=1) / np.maximum(inside.sum(axis=1), 1)[:, None]
            norm = np.linalg.norm(shift, axis=1, keepdims=True)
            shift *= np.minimum(1.0, MAX_SHIFT / np.maximum(norm, 1e-12))
        if r < ROUNDS - 1:
            shift = scipy.ndimage.gaussian_filter1d(shift, SMOOTH_FRAMES, axis=0, mode="nearest")
    return shift


def seat_offsets(joints: np.ndarray, sdf) -> np.ndarray:
    """(T, 3) float64 metres (y 0) that move the seated stretches of `joints` (T, 22, 3) whose
    pelvis has nothing under it (more than SEAT_GAP above the surface below it) onto the nearest
    seat of `sdf` (a field with `surface_below`: scene.sdf.VoxelSDF): a surface SEAT_BAND below the
    pelvis, SEAT_ABOVE_FEET above the lower ankle, SEAT_MARGIN inside its edge, within SEAT_RADIUS.
    A stretch moves by the median over its frames (0 for a supported one): a body seated on its
    seat is not moved for the frames in which it was still sitting down in front of it."""
    joints = np.asarray(joints, np.float64)
    t = len(joints)
    out = np.zeros((t, 3))
    frames = np.flatnonzero(seated(joints))
    if not len(frames):
        return out
    cell = float(sdf.voxel)
    r = int(np.ceil(SEAT_RADIUS / cell))
    dz, dx = np.meshgrid(cell * np.arange(-r, r + 1), cell * np.arange(-r, r + 1), indexing="ij")
    pelvis = joints[frames, PELVIS]
    feet = _lower_ankle(joints[frames])
    grid = np.stack(np.broadcast_arrays(pelvis[:, None, None, 0] + dx, pelvis[:, None, None, 1],
                                        pelvis[:, None, None, 2] + dz), -1)  # (F, n, n, 3) at pelvis height
    depth = pelvis[:, 1, None, None] - sdf.surface_below(grid.reshape(-1, 3)).reshape(grid.shape[:3])
    unsupported = depth[:, r, r] > SEAT_GAP
    seat = ((depth >= SEAT_BAND[0]) & (depth <= SEAT_BAND[1])
            & (pelvis[:, 1, None, None] - depth >= feet[:, None, None] + SEAT_ABOVE_FEET))
    m = int(np.ceil(SEAT_MARGIN / cell))
    yy, xx = np.mgrid[-m:m + 1, -m:m + 1]
    seat = scipy.ndimage.binary_erosion(seat, structure=(np.hypot(yy, xx) <= m)[None], border_value=0)
    distance = np.where(seat, np.hypot(dx, dz)[None], np.inf).reshape(len(frames), -1)
    best = distance.argmin(axis=1)
    # a supported frame wants no move; an unsupported one with no seat in reach has no say
    found = ~unsupported | np.isfinite(distance[np.arange(len(frames)), best])
    offset = np.stack([dx.reshape(-1)[best], dz.reshape(-1)[best]], 1) * unsupported[:, None]
    weight = np.zeros(t)
    for run in np.split(np.arange(len(frames)), np.flatnonzero(np.diff(frames) > 1) + 1):
        if not found[run].any():
            continue
        move = np.median(offset[run][found[run]], axis=0)
        if not move.any():
            continue
        lo, hi = frames[run[0]], frames[run[-1]]
        span = np.arange(max(0, lo - SEAT_RAMP), min(t, hi + SEAT_RAMP + 1))
        ramp = np.clip(1.0 - np.maximum(lo - span, span - hi) / (SEAT_RAMP + 1), 0.0, 1.0)
        take = ramp > weight[span]
        weight[span[take]] = ramp[take]
        out[span[take]] = ramp[take, None] * np.array([move[0], 0.0, move[1]])
    return out


def _lower_ankle(joints: np.ndarray) -> np.ndarray:
    """(T,) y of the lower ankle of each frame of `joints` (T, 22, 3)."""
    return joints[:, [LEFT_FOOT[0], RIGHT_FOOT[0]], 1].min(axis=1)


def seated(joints: np.ndarray) -> np.ndarray:
    """(T,) bool: frames whose pelvis is less than SEATED_DROP above its lower ankle."""
    joints = np.asarray(joints, np.float64)
    return joints[:, PELVIS, 1] - _lower_ankle(joints) < SEATED_DROP


def leg_fix(joints: np.ndarray, sdf) -> np.ndarray:
    """(T, 22, 3) float64 metres to add to the knees, ankles and toes of `joints` (T, 22, 3) so that
    each lower leg leaves the solids it is in (the floor, a seat's front): each of LEG_ITERATIONS
    steps moves the ankle and toe by the mean of (depth × outward gradient) over the shin's and
    foot's penetrating capsule samples, then a two-bone fit puts the knee back between the fixed
    hip and the moved ankle."""
    out = np.array(joints, np.float64)
    for hip, (ankle, toe) in LEGS:
        knee = int(PARENTS[ankle])
        side = "left" if hip == LEFT_HIP else "right"
        samples = np.concatenate([np.arange(5) + 5 * CAPSULE_NAMES.index(f"{side}_{part}") for part in ("shin", "foot")])
        for _ in range(LEG_ITERATIONS):
            pts, radii = capsule_points(out)
            pts, radii = pts[:, samples], radii[samples]  # (T, 10, 3)
            depth = np.maximum(radii[None] - sdf(pts.reshape(-1, 3)).reshape(len(pts), -1), 0.0)
            rows = (depth > 0).any(axis=1)
            if not rows.any():
                break
            depth, inside = depth[rows], depth[rows] > 0  # the gradient only where a leg is inside
            push = (depth[..., None] * _outward(sdf, pts[rows].reshape(-1, 3)).reshape(*depth.shape, 3)).sum(axis=1)
            push /= inside.sum(axis=1)[:, None]
            h, k, a = out[rows, hip], out[rows, knee], out[rows, ankle]
            new_knee, new_ankle = two_bone_ik(h, a + push, k - h, np.linalg.norm(k - h, axis=1, keepdims=True),
                                              np.linalg.norm(a - k, axis=1, keepdims=True))
            out[rows, toe] += new_ankle - out[rows, ankle]
            out[rows, knee], out[rows, ankle] = new_knee, new_ankle
    return out - np.asarray(joints, np.float64)


def project(joints: np.ndarray, sdf) -> np.ndarray:
    """(T, 22, 3) float64 metres the projection adds to each joint of `joints` (T, 22, 3): the slide
    onto a seat (`seat_offsets`) and the frame's root offset (`root_offsets`) on every joint, then
    the leg fix (`leg_fix`)."""
    joints = np.asarray(joints, np.float64)
    moved = joints + seat_offsets(joints, sdf)[:, None]
    moved = moved + root_offsets(moved, sdf)[:, None]
    return moved + leg_fix(moved, sdf) - joints


_fields: dict[str, Any] = {}


def scene_field(mesh) -> Any:
    """The projection's field of a scene mesh (trimesh), built once per mesh content (a few seconds)."""
    from scemos_jax.scene.sdf import VoxelSDF

    vertices, faces = np.ascontiguousarray(mesh.vertices, np.float64), np.ascontiguousarray(mesh.faces, np.int64)
    key = hashlib.sha256(vertices.tobytes() + faces.tobytes()).hexdigest()
    if key not in _fields:
        if len(_fields) >= _CACHE_SIZE:
            _fields.pop(next(iter(_fields)))
        _fields[key] = VoxelSDF(mesh, voxel=VOXEL, y_range=Y_RANGE, closed=True)
    return _fields[key]
