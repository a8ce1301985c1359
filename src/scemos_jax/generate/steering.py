"""Goal steering: a bias on the planner's logits toward tokens that bring the body nearer its goal.

A goal-input planner is told at every BEV capture where to go (its goal head's reading of the
overhead view and the text, or the oracle's target: generate/goals.py), and teacher-forced it uses
that goal; but sampled over a walk it drifts (docs/decisions.md: a median 21° off the target's
bearing even with the true goal), because its training rows only ever show the recorded walks,
never a body that is off course. Steering closes that loop at sampling time, with what every code
does to the root:

- `code_motion`: per code k, the mean root motion over one token (left m, forward m, yaw change
  rad, in the body frame where the token starts), measured on the tokenizer's own reconstructions
  of the train split (codes are consistent: within a code the forward step varies by 3 cm against
  16 cm across codes, the turn by 0.04 rad against 0.28);
- `logit_bias`: for each code, the seconds it saves on an estimate of the time to the goal
  (distance / SPEED + |bearing| / TURN_RATE, the bearing term faded in over the first metre),
  per token duration, times `strength`. Within NEAR metres of the goal the bias is zero, so the
  planner alone chooses how to stop, sit or lie there.

- `approach_point` / `lead`: a goal on a seat or a bed (the surface under it higher than STEP) is
  approached from the floor beside it: steering leads to the nearest floor cell with CLEARANCE
  around it, then, once the body is about as near the goal as that point is, to the goal itself.
  Led straight at a seated end position, bodies walked onto the seat and the decoder, reading the
  seat under the root, stood them on it (validation rooms: 4 of 22 navigation sit cases seated by
  the strict rule; led to the floor beside it first, 11 of 22; on the test rooms no change, 21
  against 22 of 84; BENCHMARKS.md, "Approach point and scene projection").

- `settled`: a body led to a raised goal that sits or lies there, still, on the raised surface
  within ARRIVED of the goal for SETTLE_TOKENS tokens running has done what the instruction asked,
  and the loop ends the instruction (END). Left to itself the planner often sat down on the seat and
  then, with frames of its budget left, stood up again or slid off (on the seed-1 tuning world 32
  of 59 failed at-target sit motions had been seated on the seat at some frame).

strength 0 is the planner alone. The goal is the world (x, z) the loop gave at the latest capture.
"""

from __future__ import annotations

import numpy as np
import scipy.ndimage

from scemos_jax.generate.projection import SEAT_GAP, SEATED_DROP
from scemos_jax.motion.layout import RIC, ROOT_HEIGHT, ROOT_PLANAR_VEL, ROOT_YAW_VEL
from scemos_jax.motion.origin import MotionOrigin
from scemos_jax.motion.trajectory import body_from_world, decode_host, world_from_body
from scemos_jax.skeleton import LEFT_FOOT, RIGHT_FOOT

DEFAULT_STRENGTH = 5.0  # chosen on the validation rooms (BENCHMARKS.md, "Goal steering")
SPEED = 1.0  # m/s: the time-to-goal estimate's walking speed
TURN_RATE = 1.5  # rad/s: its turning speed
NEAR = 0.3  # m: no bias this close to the goal
STEP = 0.3  # m: a surface under the goal higher than this is sat or lain on from beside it, not walked onto
FLOOR = 0.05  # m: a map cell this low is floor
SWITCH = 0.3  # m: steer at the goal once the body is no farther from it than its approach point is, plus this
CLEARANCE = 0.2  # m: floor free of anything higher this far around a standing point (the body's radius)
ARRIVED = 0.5  # m: a settled body this near its raised goal has arrived
SETTLE_TOKENS = 2  # tokens settled in a row before the instruction ends
STILL = 0.03  # m: the most the root may rise or sink within a settled token
_ANKLES = (LEFT_FOOT[0] - 1, RIGHT_FOOT[0] - 1)  # RIC rows of the ankles (RIC holds joints 1..21)


def code_motion(codes: np.ndarray, root: np.ndarray, fps: float, codebook_size: int) -> np.ndarray:
    """(K, 3) float32 mean (left, forward, yaw change) of each code's token. codes: (N,) of one or
    more sequences; root: (N, frames_per_token, 3) their reconstructions' root channels in SI units
    (features[..., :3]: yaw velocity, left and forward velocity). Codes never seen get zeros."""
    codes = np.asarray(codes, np.int64)
    root = np.asarray(root, np.float64)
    n = root.shape[0]
    if root.ndim != 3 or root.shape[2] != ROOT_PLANAR_VEL.stop or len(codes) != n:
        raise ValueError(f"code_motion: codes {codes.shape} and root channels {root.shape} disagree")
    # One velocity more than frames so that decode_host's last state is after all of the token's.
    yaw_vel = np.concatenate([root[..., ROOT_YAW_VEL][..., 0], np.zeros((n, 1))], axis=1)
    planar = np.concatenate([root[..., ROOT_PLANAR_VEL], np.zeros((n, 1, 2))], axis=1)
    zero = np.zeros(n)
    yaw, xz = decode_host(yaw_vel, planar, MotionOrigin(x=zero, z=zero, yaw=zero), fps)
    per_token = np.concatenate([body_from_world(np.zeros((n, 3)), xz[:, -1]), yaw[:, -1:]], axis=1)
    counts = np.bincount(codes, minlength=codebook_size).astype(np.float64)
    sums = np.stack([np.bincount(codes, weights=per_token[:, j], minlength=codebook_size) for j in range(3)], 1)
    return (sums / np.maximum(counts, 1.0)[:, None]).astype(np.float32)


def approach_point(goal: np.ndarray, maps: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(B, 2) world (x, z) to steer toward for goals (B, 2): the goal itself where the surface under
    it is floor or a step (<= STEP), else the nearest floor cell of its height map with CLEARANCE
    of floor around it (where the body stands to sit or lie down on what is at the goal; the goal
    where the map has none). maps: (B, g, g) height maps centred on the goals at yaw 0 (rows along
    +z, columns along +x: heightmap.body_frame_points), offsets: their cell offsets (g,) m."""
    goal, maps, offsets = np.asarray(goal, np.float64), np.asarray(maps), np.asarray(offsets, np.float64)
    g = len(offsets)
    cell = float(offsets[1] - offsets[0]) if g > 1 else 1.0
    r = int(np.ceil(CLEARANCE / cell))
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    disk = np.hypot(yy, xx) * cell <= CLEARANCE
    dz, dx = np.meshgrid(offsets, offsets, indexing="ij")  # row i: forward (+z at yaw 0), column j: left (+x)
    out = goal.copy()
    under = surface_under(maps)
    for b in range(len(goal)):
        if under[b] <= STEP:
            continue
        free = scipy.ndimage.binary_erosion(maps[b] <= FLOOR, structure=disk, border_value=1)
        if free.any():
            d = np.where(free, np.hypot(dx, dz), np.inf)
            i, j = np.unravel_index(np.argmin(d), d.shape)
            out[b] = goal[b] + np.array([dx[i, j], dz[i, j]])
    return out


def surface_under(maps: np.ndarray) -> np.ndarray:
    """(B,) the height under the centre of height maps (B, g, g) (the highest of its 2 x 2 centre cells)."""
    c = np.shape(maps)[1] // 2
    return np.asarray(maps)[:, c - 1:c + 1, c - 1:c + 1].max(axis=(1, 2))


def lead(pose: np.ndarray, goal: np.ndarray, point: np.ndarray) -> np.ndarray:
    """(B, 2) what to steer toward from poses (B, 3): the approach point (B, 2) while the body is
    farther from the goal (B, 2) than the point is (plus SWITCH), then the goal itself."""
    goal, point = np.asarray(goal, np.float64), np.asarray(point, np.float64)
    body = np.hypot(*(np.asarray(pose, np.float64)[:, :2] - goal).T)
    return np.where((body <= np.hypot(*(point - goal).T) + SWITCH)[:, None], goal, point)


def settled(frames: np.ndarray, surface: np.ndarray, pose: np.ndarray, goal: np.ndarray,
            raised: np.ndarray) -> np.ndarray:
    """(B,) bool: motions whose last token, frames (B, F, 263) in SI units, sat or lay still on a
    raised surface near a raised goal: the pelvis less than SEATED_DROP above the lower ankle, the root
    0 to SEAT_GAP above `surface` (B,) (the height under it, higher than STEP) and moving up or down
    by at most STILL within the token, the pose (B, 3) within ARRIVED of `goal` (B, 2); `raised` (B,)
    marks the goals steering leads to by an approach point."""
    frames = np.asarray(frames, np.float64)
    ric_y = frames[:, -1, RIC][:, 1::3]  # (B, 21) joints 1..21 above (+) or below the root
    drop = -ric_y[:, list(_ANKLES)].min(axis=1)
    root_y = frames[:, :, ROOT_HEIGHT][..., 0]  # (B, F)
    gap = root_y[:, -1] - np.asarray(surface, np.float64)
    near = np.hypot(*(np.asarray(pose, np.float64)[:, :2] - np.asarray(goal, np.float64)).T) <= ARRIVED
    return (np.asarray(raised, bool) & near & (drop < SEATED_DROP) & (np.asarray(surface) > STEP)
            & (gap > 0.0) & (gap <= SEAT_GAP) & (np.ptp(root_y, axis=1) <= STILL))


def time_to_goal(pose: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """(B,) seconds estimated from poses (B, 3) (x, z, yaw) to world goals (B, 2)."""
    left, forward = body_from_world(pose, goal).T
    distance = np.hypot(left, forward)
    bearing = np.abs(np.arctan2(left, forward))
    return distance / SPEED + np.minimum(1.0, distance) * bearing / TURN_RATE


def logit_bias(pose: np.ndarray, goal: np.ndarray, table: np.ndarray, strength: float,
               token_seconds: float, also_near: np.ndarray | None = None) -> np.ndarray:
    """(B, K+1) float32: strength x the time each code saves toward `goal` (B, 2) from `pose` (B, 3),
    in token durations; END and every code of a motion within NEAR of its goal (or of `also_near`
    (B, 2), the goal proper while steering leads to its approach point) get 0."""
    pose, goal, table = (np.asarray(a, np.float64) for a in (pose, goal, table))
    b, k = len(pose), len(table)
    poses = np.repeat(pose, k, axis=0)  # row i·K + j: motion i after code j
    after = np.concatenate([world_from_body(poses, np.tile(table[:, :2], (b, 1))),
                            poses[:, 2:] + np.tile(table[:, 2:], (b, 1))], axis=1)
    saved = time_to_goal(pose, goal)[:, None] - time_to_goal(after, np.repeat(goal, k, axis=0)).reshape(b, k)
    near = np.hypot(*body_from_world(pose, goal).T) <= NEAR
    if also_near is not None:
        near |= np.hypot(*body_from_world(pose, np.asarray(also_near, np.float64)).T) <= NEAR
    bias = np.where(near[:, None], 0.0, float(strength) * saved / float(token_seconds))
    return np.concatenate([bias, np.zeros((b, 1))], axis=1).astype(np.float32)
