"""Footstep animation: a list of footsteps -> rig parameters with planted feet.

Feet come from foot_tracks.py: a planted foot never slides (its heel peels off about the toe
before a stride), a swinging foot clears the higher of its start and landing surfaces by
`clearance`. The pelvis moves smoothly through the support points between the feet (one per
step, passed just before the landing) with a person's small speed rise and fall within each
step and a sideways sway over the planted foot, at the standing height above the surface
underfoot, lowered where a leg would not reach.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.ndimage import maximum_filter1d

from scemos_jax.rotations import yaw_to_matrix
from scemos_jax.sources.procedural.character import Character
from scemos_jax.sources.procedural.foot_tracks import foot_tracks
from scemos_jax.sources.procedural.motion_curves import min_jerk, nearest_angle, smooth
from scemos_jax.sources.procedural.motion_rig import RigParams

LEG_REACH = 0.99       # fraction of the full leg length the pelvis height cap allows
SWING_FRAC = 0.78      # swing / step time: a swing is 39 % of the stride, stance 61 % (people ~60 %)
PASS = 0.70            # the pelvis passes the point between the feet this far into a step (landing: SWING_FRAC)
SPEED_SWING = 0.18     # relative rise and fall of the pelvis speed within a step (std/mean ~11 %)
SWAY = 0.12            # sideways pelvis shift over the planted foot, in foot widths


@dataclasses.dataclass(frozen=True)
class Step:
    """One footstep: which foot (0 left, 1 right), where the ankle lands (x, z), the surface
    height there (m) and the foot's yaw (rad)."""

    side: int
    xz: tuple
    ground: float
    yaw: float


def feet_of(char: Character, state: RigParams) -> list[dict]:
    """The two planted feet of a 1-frame standing state: xz, ground height, yaw."""
    out = []
    for side in range(2):
        a = state.ankle[-1, side]
        out.append({"xz": a[[0, 2]].copy(), "ground": float(a[1] - char.ankle_height),
                    "yaw": float(state.foot_yaw[-1, side])})
    return out


def _pelvis_xz(t: np.ndarray, start_xz: np.ndarray, knots_t: np.ndarray, knots_xz: np.ndarray) -> np.ndarray:
    """(N+1, 2) pelvis track through the support points: monotone cubic through `knots_xz` at
    `knots_t`, at rest at the start and after the last knot; between knots the speed rises and
    falls by +-SPEED_SWING around its mean, fastest at the knots (double support)."""
    if len(knots_t) == 0:
        return np.repeat(np.asarray(start_xz, np.float64)[None], len(t), 0)
    kt = np.r_[-1.0, 0.0, knots_t, knots_t[-1] + 1.0]           # repeated ends: zero velocity there
    kx = np.concatenate([[start_xz, start_xz], knots_xz, knots_xz[-1:]])
    xz = PchipInterpolator(kt, kx, axis=0)(t)
    v = np.gradient(xz, t, axis=0)
    speed = np.linalg.norm(v, axis=1)
    k = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, len(kt) - 2)
    span = kt[k + 1] - kt[k]
    phase = 2 * np.pi * (t - kt[k]) / span
    surge = SPEED_SWING * speed * span / (2 * np.pi) * np.sin(phase)
    return xz + (surge / np.maximum(speed, 1e-9))[:, None] * v


def animate_steps(char: Character, state: RigParams, steps: list[Step], fps: float,
                  step_time: float = 0.55, swing_frac: float = SWING_FRAC, clearance: float = 0.07,
                  lead: float = 0.15, settle: float = 0.4, fade: float = 0.5):
    """Animate `steps` from the standing 1-frame `state`.

    Returns (params, contact): params covers the frames after `state` (N frames), contact (N, 2)
    bool is True while each foot is planted. Durations in seconds; a foot swings for
    swing_frac * step_time and the next step starts a step_time later.
    """
    feet = feet_of(char, state)
    n = len(steps)
    swing = swing_frac * step_time
    total = lead + max(n - 1, 0) * step_time + (swing if n else 0.0) + settle
    N = max(2, int(np.ceil(total * fps)))
    t = np.arange(N + 1) / fps                                  # frame 0 = the given state
    starts = lead + np.arange(n) * step_time
    # The pelvis passes over the point between the feet shortly before each landing.
    support, now = [], [f["xz"] for f in feet]
    for st in steps:
        now[st.side] = np.asarray(st.xz, np.float64)
        support.append(0.5 * (now[0] + now[1]))
    centre = _pelvis_xz(t, state.pelvis[-1, [0, 2]], starts + PASS * step_time, np.asarray(support).reshape(-1, 2))
    tr = foot_tracks(char, feet, steps, t, starts, step_time, swing, clearance, centre)
    ankle, xz, contact = tr.ankle, tr.xz, tr.planted
    body_yaw = smooth(0.5 * (tr.yaw[:, 0] + tr.yaw[:, 1]), 0.12 * fps)
    target_y = smooth(0.5 * (tr.ground[0] + tr.ground[1]), 0.12 * fps) + char.standing_pelvis_height()
    f0 = 1.0 - min_jerk(t / fade)                              # start offsets fade out over `fade` s
    # Sideways over the planted foot while the other swings (from 0 at the given state).
    sway = smooth(contact[0].astype(float) - contact[1].astype(float), 0.1 * fps)
    sway = sway - sway[0] * f0
    left = np.stack([np.cos(body_yaw), -np.sin(body_yaw)], -1)
    centre = centre + (SWAY * char.foot_width * sway)[:, None] * left
    body_yaw = body_yaw + (state.yaw[-1] - body_yaw[0]) * f0
    target_y = target_y + (state.pelvis[-1, 1] - target_y[0]) * f0

    hip = char.offsets["hip"]
    cap = np.full(N + 1, np.inf)
    for side in range(2):
        off = np.einsum("tij,j->ti", yaw_to_matrix(body_yaw), hip * (np.array([-1.0, 1, 1]) if side else 1.0))
        d = np.linalg.norm(centre + off[:, [0, 2]] - ankle[:, side, [0, 2]], axis=1)
        reach = np.sqrt(np.maximum((LEG_REACH * char.leg) ** 2 - d ** 2, 0.0))
        cap = np.minimum(cap, ankle[:, side, 1] + reach - hip[1])
    # Lower the pelvis where a leg would not reach, by a rounded envelope of the shortfall (a
    # plain min with the cap leaves a V-shaped notch at every step).
    short = maximum_filter1d(np.maximum(target_y - cap, 0.0), 2 * int(round(0.1 * fps)) + 1, mode="nearest")
    pelvis_y = np.minimum(target_y - smooth(short, 0.04 * fps), cap)

    fwd = np.stack([np.sin(body_yaw), np.cos(body_yaw)], -1)
    swing_of = [np.sum((xz[1 - s] - centre) * fwd, -1) for s in range(2)]  # opposite foot's forward offset
    arm_flex = np.stack([np.clip(0.05 + 0.9 * swing_of[s], -0.35, 0.45) for s in range(2)], 1)
    walking = smooth((~contact[0] | ~contact[1]).astype(float), 0.15 * fps)
    lean = 0.03 + 0.04 * walking
    arm_flex = state.arm_flex[-1] + (arm_flex - state.arm_flex[-1]) * np.minimum(walking * 3, 1)[:, None]
    blend = (1.0 - f0)[:, None]
    elbow = state.elbow[-1] + ((0.2 + 0.5 * np.maximum(arm_flex, 0)) - state.elbow[-1]) * blend
    abd = state.arm_abd[-1] + (0.12 - state.arm_abd[-1]) * blend
    lean = state.lean[-1] + (lean - state.lean[-1]) * blend[:, 0]

    params = RigParams(
        pelvis=np.stack([centre[:, 0], pelvis_y, centre[:, 1]], 1), yaw=body_yaw,
        pitch=state.pitch[-1] * f0, lean=lean, ankle=ankle, foot_yaw=tr.yaw,
        foot_pitch=tr.pitch, arm_flex=arm_flex, arm_abd=abd, elbow=elbow)
    return RigParams(**{k: getattr(params, k)[1:] for k in params.__dataclass_fields__}), contact[:, 1:].T


def turn_steps(char: Character, state: RigParams, new_yaw: float, max_turn: float = np.radians(50)) -> list[Step]:
    """Steps that turn a standing body in place to `new_yaw`, leading with the foot on the turn's side."""
    feet = feet_of(char, state)
    centre = 0.5 * (feet[0]["xz"] + feet[1]["xz"])
    ground = [feet[0]["ground"], feet[1]["ground"]]
    yaw0 = float(state.yaw[-1])
    target = nearest_angle(new_yaw, yaw0)
    delta = target - yaw0
    if abs(delta) < np.radians(8):
        return []
    n_pairs = int(np.ceil(abs(delta) / (2 * max_turn)))
    lead_side = 0 if delta > 0 else 1          # yaw increases towards the left
    steps = []
    for k in range(1, n_pairs + 1):
        y = yaw0 + delta * k / n_pairs
        left = np.array([np.cos(y), -np.sin(y)])
        for side in (lead_side, 1 - lead_side):
            sign = 1.0 if side == 0 else -1.0
            steps.append(Step(side, tuple(centre + sign * left * char.foot_width / 2), ground[side], y))
    return steps
