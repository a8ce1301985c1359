"""Procedural actions on furniture: sitting and standing up, lying down and getting up, stepping
onto and off a platform, idling. Each returns rig parameters for the frames after a given state.

Key poses are solved so bone lengths stay exact (the rig's two-bone leg IK) and the capsule body
(body/capsules.py) rests ON the supporting surface; transitions between key poses are
minimum-jerk blends of the rig parameters. Feet that carry weight keep a constant ankle target.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from scemos_jax.body.capsules import capsule_points
from scemos_jax.skeleton import yaw_forward, yaw_left
from scemos_jax.sources.procedural.character import Character
from scemos_jax.sources.procedural.locomotion import Step, animate_steps, feet_of, turn_steps
from scemos_jax.sources.procedural.motion_curves import frames, min_jerk, nearest_angle, ramp, window
from scemos_jax.sources.procedural.motion_rig import FIELDS, RigParams, pose_joints, standing_params

REST_GAP = 0.004         # m between a resting capsule and the surface under it
PELVIS_RADIUS = 0.075    # the pelvis band of capsules.CAPSULES
THIGH_RADIUS = 0.070


class Infeasible(Exception):
    """This character cannot perform this action on this object (too high, too short, no room)."""


@dataclasses.dataclass
class Seat:
    """Where and how a body sits: the seated key pose and the stance from which it sits down."""

    seated: RigParams        # 1 frame
    stance_xz: np.ndarray    # point between the feet
    yaw: float               # facing of the seated body
    height: float            # seat surface y
    depth_in: float          # how far behind the seat's front edge the hips rest, m


def _xyz(xz, y):
    return np.array([xz[0], y, xz[1]], np.float64)


def blend(a: RigParams, b: RigParams, s: np.ndarray, windows: dict | None = None) -> RigParams:
    """Minimum-jerk blend of two 1-frame states at phases s (N,); `windows` maps a field to the
    (start, end) sub-interval of s over which that field moves (default the whole of it)."""
    windows = windows or {}
    out = {}
    for k in FIELDS:
        lo, hi = windows.get(k, (0.0, 1.0))
        w = min_jerk(window(s, lo, hi))
        va, vb = getattr(a, k)[-1], getattr(b, k)[-1]
        if k in ("yaw", "foot_yaw"):
            vb = va + (np.pi - np.mod(np.pi - (vb - va), 2 * np.pi))   # turn the short way
        out[k] = va[None] + (vb - va)[None] * w.reshape((-1,) + (1,) * va.ndim)
    return RigParams(**out)


def solve_seat(char: Character, spot_xz, yaw: float, height: float, depth: float) -> Seat:
    """The seated pose on a seat of surface `height` whose front edge is depth/2 ahead of
    `spot_xz` along `yaw` (the seated facing). Feet flat on the floor (y = 0).

    The thighs rest on the seat (or on its front edge when the seat is high for this body, which
    tilts them down); the knee angle is chosen so that the shins reach the floor.
    Raises Infeasible when no such pose exists.
    """
    f, l = yaw_forward(yaw), yaw_left(yaw)
    edge = np.asarray(spot_xz, np.float64) + f * depth / 2
    hb_max = min(0.8 * char.thigh, depth - 0.15)    # hips behind the front edge; leaves room for the back
    if hb_max < 0.12:
        raise Infeasible(f"seat {depth:.2f} m deep is too shallow")
    hip_drop = -char.offsets["hip"][1]
    knee_goal = char.ankle_height + 0.96 * char.shin
    best = None
    # Sit as deep and as flat on the seat as the legs allow: on a seat high for this body the
    # thighs tilt down over the front edge and the hips move towards it (perching).
    for hb in np.arange(hb_max, 0.0999, -0.02):
        for a in np.radians(np.arange(-35.0, 40.01, 0.5)):
            # Pelvis band on the seat, or the thigh capsule resting on the front edge if that is higher.
            on_edge = height + THIGH_RADIUS / np.cos(a) + hb * np.tan(a) if a > 0 else -np.inf
            hip_y = max(height + PELVIS_RADIUS + REST_GAP, on_edge + REST_GAP)
            knee_y = hip_y - char.thigh * np.sin(a)
            if not char.ankle_height + 0.85 * char.shin <= knee_y <= char.ankle_height + 0.99 * char.shin:
                continue
            gap = hip_y - (height + PELVIS_RADIUS + REST_GAP)
            cost = gap + 0.15 * (hb_max - hb) + 0.2 * abs(knee_y - knee_goal)
            if best is None or cost < best[0]:
                best = (cost, a, hip_y, knee_y, hb)
    if best is None:
        raise Infeasible(f"seat height {height:.2f} m does not fit a {char.height:.2f} m body")
    _, a, hip_y, knee_y, hb = best
    pelvis_xz = edge - f * hb
    knee_fwd = char.thigh * np.cos(a)
    ankle_fwd = knee_fwd + np.sqrt(char.shin ** 2 - (knee_y - char.ankle_height) ** 2)
    stance = pelvis_xz + f * ankle_fwd
    st = standing_params(char, stance, yaw)
    seated = RigParams(
        pelvis=_xyz(pelvis_xz, hip_y + hip_drop)[None], yaw=np.array([yaw]), pitch=np.zeros(1),
        lean=np.full(1, 0.06), ankle=st.ankle, foot_yaw=st.foot_yaw, foot_pitch=np.zeros((1, 2)),
        arm_flex=np.full((1, 2), 0.55), arm_abd=np.full((1, 2), 0.16), elbow=np.full((1, 2), 0.95))
    return Seat(seated, stance, float(yaw), float(height), float(hb))


def sit_down(char: Character, state: RigParams, seat: Seat, fps: float, seconds: float = 1.7) -> RigParams:
    """From standing at the seat's stance (facing away from the seat) down onto the seat."""
    s = ramp(frames(seconds, fps))
    p = blend(state, seat.seated, s, {"arm_flex": (0.3, 1.0), "elbow": (0.3, 1.0)})
    # The hips come down just in front of the seat's edge, then shift back onto the seat, so the
    # thighs never cut the edge.
    a, b = state.pelvis[-1], seat.seated.pelvis[-1]
    f = _xyz(yaw_forward(seat.yaw), 0.0)
    mid = b + f * (seat.depth_in + 0.03) + np.array([0.0, 0.01, 0.0])
    h1, h2 = min_jerk(window(s, 0.0, 0.65))[:, None], min_jerk(window(s, 0.6, 1.0))[:, None]
    p.pelvis = a + (mid - a) * h1 + (b - mid) * h2
    p.lean = p.lean + 0.55 * np.sin(np.pi * window(s, 0.0, 0.85))   # lean forward over the feet
    p.ankle[:] = state.ankle[-1]
    p.pelvis[:, 1] = np.minimum(p.pelvis[:, 1], reach_cap(char, p))
    return p


def reach_cap(char: Character, p: RigParams, reach: float = 0.99) -> np.ndarray:
    """(T,) highest pelvis y at which both legs still reach their ankle targets (upright pelvis)."""
    from scemos_jax.sources.procedural.motion_rig import body_frame
    R = body_frame(p.yaw, p.pitch)
    cap = np.full(len(p), np.inf)
    for side in range(2):
        off = R @ (char.offsets["hip"] * (np.array([-1.0, 1, 1]) if side else 1.0))
        d = np.linalg.norm(p.pelvis[:, [0, 2]] + off[:, [0, 2]] - p.ankle[:, side, [0, 2]], axis=1)
        cap = np.minimum(cap, p.ankle[:, side, 1] - off[:, 1]
                         + np.sqrt(np.maximum((reach * char.leg) ** 2 - d ** 2, 0.0)))
    return cap


def idle(char: Character, state: RigParams, fps: float, seconds: float, rng: np.random.Generator) -> RigParams:
    """Standing (or sitting, lying) still with a subtle sway and breathing; the feet do not move."""
    n = frames(seconds, fps)
    t = np.arange(1, n + 1) / fps
    p = state.repeat(n)
    yaw = float(state.yaw[-1])
    standing = abs(float(state.pitch[-1])) < 0.1
    ph = rng.uniform(0, 2 * np.pi, 3)
    fade = np.minimum(min_jerk(t / 0.6), min_jerk((seconds - t) / 0.6))
    sway = (0.006 if standing else 0.0) * np.sin(2 * np.pi * t / 3.1 + ph[0]) * fade
    breathe = 0.003 * np.sin(2 * np.pi * t / 3.9 + ph[1]) * fade
    p.pelvis = p.pelvis + np.stack([sway * np.cos(yaw), -0.004 * fade, -sway * np.sin(yaw)], 1)
    p.lean = p.lean + breathe
    p.arm_flex = p.arm_flex + (0.03 * np.sin(2 * np.pi * t / 4.3 + ph[2]) * fade)[:, None]
    return p


def solve_lying(char: Character, bed: dict, spot_side: int) -> tuple[RigParams, np.ndarray]:
    """The lying key pose on a bed affordance and the point along its axis where to sit first.

    The body lies on its back along the bed axis, head towards `bed["yaw"]`, its head 15 cm from the
    head end; every capsule rests on the surface. Returns (pose, pelvis xz).
    """
    H, c, (w, L), head_yaw = float(bed["height"]), np.asarray(bed["center"], float), bed["size"], float(bed["yaw"])
    body_yaw = head_yaw + np.pi
    hd = yaw_forward(head_yaw)
    probe = RigParams(
        pelvis=np.zeros((1, 3)), yaw=np.array([body_yaw]), pitch=np.full(1, np.pi / 2), lean=np.zeros(1),
        ankle=np.zeros((1, 2, 3)), foot_yaw=np.full((1, 2), body_yaw), foot_pitch=np.full((1, 2), 1.2),
        arm_flex=np.full((1, 2), 0.08), arm_abd=np.full((1, 2), 0.22), elbow=np.full((1, 2), 0.15))
    J = pose_joints(char, probe)
    fwd = _xyz(yaw_forward(body_yaw), 0.0)
    for side, hip in enumerate((1, 2)):
        probe.ankle[0, side] = J[0, hip] + fwd * 0.975 * char.leg - np.array([0, 0.03, 0])
    J = pose_joints(char, probe)
    pts, radii = capsule_points(J[0], 5)
    lift = H + REST_GAP - float(np.min(pts[:, 1] - radii))
    along = pts[:, [0, 2]] @ hd                       # positions along the head direction, pelvis at 0
    head_end = L / 2 - 0.05
    shift = head_end - float(np.max(along + radii))
    if float(np.min(along - radii)) + shift < -L / 2 + 0.02:
        raise Infeasible(f"a {char.height:.2f} m body does not fit a {L:.2f} m bed")
    offset = _xyz(c + hd * shift, lift)
    probe.pelvis = probe.pelvis + offset
    probe.ankle = probe.ankle + offset
    return probe, c + hd * shift


def lie_down(char: Character, state: RigParams, lying: RigParams, fps: float, seconds: float = 3.2) -> RigParams:
    """From sitting on the bed's side to lying along it: turn, lean back, swing the legs up."""
    s = ramp(frames(seconds, fps))
    target = lying.frame(0)
    target.yaw = np.array([nearest_angle(float(lying.yaw[0]), float(state.yaw[-1]))])
    target.foot_yaw = np.full((1, 2), float(target.yaw[0]))
    # Lift the legs first (thighs rise off the edge), then turn onto the bed and lie back.
    p = blend(state, target, s, {"pitch": (0.35, 0.95), "yaw": (0.3, 0.85), "pelvis": (0.3, 0.9),
                                 "foot_yaw": (0.3, 0.85), "foot_pitch": (0.5, 1.0), "lean": (0.3, 0.9)})
    p.pelvis[:, 1] += 0.08 * np.sin(np.pi * window(s, 0.2, 0.95))   # weight comes off the edge while turning
    a, b = state.ankle[-1], target.ankle[-1]
    lift = max(a[0, 1], a[1, 1], b[0, 1], b[1, 1]) + 0.15
    hz = min_jerk(window(s, 0.3, 0.85))
    up = min_jerk(window(s, 0.0, 0.3))
    down = min_jerk(window(s, 0.75, 1.0))
    for side in range(2):
        y = a[side, 1] + (lift - a[side, 1]) * up
        y = y + (b[side, 1] - lift) * down
        xz = a[side, [0, 2]] + (b[side, [0, 2]] - a[side, [0, 2]]) * hz[:, None]
        p.ankle[:, side] = np.stack([xz[:, 0], y, xz[:, 1]], 1)
    return p


def step_onto(char: Character, state: RigParams, step: dict, surface_height, fps: float):
    """Step up onto a platform from its front spot and stand on it; returns (params, contact)."""
    edge_dir = float(step["yaw"])
    f = yaw_forward(edge_dir)
    c = np.asarray(step["center"], float)
    depth = float(step["size"][1])
    edge = c - f * depth / 2
    feet = feet_of(char, state)
    lead = 0 if np.dot(feet[0]["xz"] - feet[1]["xz"], f) < 0 else 1
    base = 0.5 * (feet[0]["xz"] + feet[1]["xz"])
    lat = base - edge - f * np.dot(base - edge, f)          # lateral offset of the stance from the edge's middle
    top = edge + lat + f * min(0.32, depth / 2)
    pre = edge + lat - f * 0.27
    l = yaw_left(edge_dir)
    half = char.foot_width / 2
    steps = []
    for side, where in ((lead, pre), (1 - lead, top), (lead, top)):
        xz = where + (half if side == 0 else -half) * l
        steps.append(Step(side, tuple(xz), float(surface_height(xz[None])[0]), edge_dir))
    if np.linalg.norm(steps[0].xz - np.mean([fo["xz"] for fo in feet], 0)) < 0.08:
        steps = steps[1:]
    return animate_steps(char, state, steps, fps, step_time=0.7, swing_frac=0.7, clearance=0.10)


def step_off(char: Character, state: RigParams, step: dict, surface_height, fps: float):
    """Turn around on a platform and step down to the floor in front of it; returns (params, contact)."""
    edge_dir = float(step["yaw"])
    back = edge_dir + np.pi
    f = yaw_forward(edge_dir)
    c = np.asarray(step["center"], float)
    edge = c - f * float(step["size"][1]) / 2
    parts, contacts = [], []
    for_turn = turn_steps(char, state, back)
    if for_turn:
        p, k = animate_steps(char, state, for_turn, fps, step_time=0.6)
        parts.append(p), contacts.append(k)
        state = p.last()
    feet = feet_of(char, state)
    base = 0.5 * (feet[0]["xz"] + feet[1]["xz"])
    lat = base - edge - f * np.dot(base - edge, f)
    down = edge + lat - f * 0.28
    l = yaw_left(back)
    half = char.foot_width / 2
    steps = [Step(side, tuple(down + (half if side == 0 else -half) * l),
                  float(surface_height((down + (half if side == 0 else -half) * l)[None])[0]), back)
             for side in (0, 1)]
    p, k = animate_steps(char, state, steps, fps, step_time=0.7, swing_frac=0.7, clearance=0.10)
    parts.append(p), contacts.append(k)
    return RigParams.concat(parts), np.concatenate(contacts)
