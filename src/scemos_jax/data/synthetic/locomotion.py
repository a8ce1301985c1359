"""Footstep animation: a list of footsteps -> rig parameters with planted feet.

A foot in stance does not move at all (its ankle target is constant); a swinging foot lifts
first, travels with a minimum-jerk profile and lands straight down, clearing the higher of its
start and landing surfaces by `clearance`. The pelvis follows the support between the feet, at the
standing height above the surface underfoot, and is lowered where a leg would not reach.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from scemos_jax.data.synthetic.character import Character
from scemos_jax.data.synthetic.motion_curves import min_jerk, nearest_angle, smooth, window
from scemos_jax.data.synthetic.motion_rig import RigParams
from scemos_jax.rotations import yaw_to_matrix

LEG_REACH = 0.99       # fraction of the full leg length the pelvis height cap allows
HORIZONTAL_LAG = 0.15  # fraction of a swing at each end during which the foot moves only vertically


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


def _swing_height(s: np.ndarray, y0: float, y1: float, clearance: float) -> np.ndarray:
    """Sole height over swing phase s in [0, 1]: rise to the apex, then land; upward steps peak
    early and downward ones late, so the foot is above the higher surface while it crosses the edge."""
    apex = max(y0, y1) + clearance
    t_apex = 0.4 if y1 > y0 + 0.02 else (0.6 if y1 < y0 - 0.02 else 0.5)
    up = y0 + (apex - y0) * min_jerk(s / t_apex)
    down = apex + (y1 - apex) * min_jerk((s - t_apex) / (1.0 - t_apex))
    return np.where(s < t_apex, up, down)


def animate_steps(char: Character, state: RigParams, steps: list[Step], fps: float,
                  step_time: float = 0.55, swing_frac: float = 0.7, clearance: float = 0.07,
                  lead: float = 0.15, settle: float = 0.4, fade: float = 0.5):
    """Animate `steps` from the standing 1-frame `state`.

    Returns (params, contact): params covers the frames after `state` (N frames), contact (N, 2)
    bool is True while each foot is planted. Durations in seconds.
    """
    feet = feet_of(char, state)
    n = len(steps)
    swing = swing_frac * step_time
    total = lead + max(n - 1, 0) * step_time + (swing if n else 0.0) + settle
    N = max(2, int(np.ceil(total * fps)))
    t = np.arange(N + 1) / fps                                  # frame 0 = the given state
    xz = np.zeros((2, N + 1, 2))
    sole = np.zeros((2, N + 1))
    yaw = np.zeros((2, N + 1))
    ground = np.zeros((2, N + 1))                               # surface under each foot's track
    contact = np.ones((2, N + 1), bool)
    for side in range(2):
        xz[side] = feet[side]["xz"]
        sole[side] = ground[side] = feet[side]["ground"]
        yaw[side] = feet[side]["yaw"]
    current = [dict(f) for f in feet]
    for i, st in enumerate(steps):
        k, t0 = st.side, lead + i * step_time
        s = (t - t0) / swing
        during, after = (s > 0) & (s < 1), s >= 1
        prev = current[k]
        new_yaw = nearest_angle(st.yaw, prev["yaw"])
        h = min_jerk(window(s[during], HORIZONTAL_LAG, 1.0 - HORIZONTAL_LAG))
        xz[k, during] = prev["xz"] + (np.asarray(st.xz) - prev["xz"]) * h[:, None]
        yaw[k, during] = prev["yaw"] + (new_yaw - prev["yaw"]) * h
        sole[k, during] = _swing_height(s[during], prev["ground"], st.ground, clearance)
        ground[k, during] = prev["ground"] + (st.ground - prev["ground"]) * h
        contact[k, during] = False
        xz[k, after], yaw[k, after], sole[k, after], ground[k, after] = st.xz, new_yaw, st.ground, st.ground
        current[k] = {"xz": np.asarray(st.xz, np.float64), "ground": float(st.ground), "yaw": new_yaw}

    ankle = np.stack([np.concatenate([xz[s][:, :1], (sole[s] + char.ankle_height)[:, None], xz[s][:, 1:]], 1)
                      for s in range(2)], 1)                    # (N+1, 2, 3)
    # Pelvis over the support, shifted towards the planted foot.
    sigma = 0.12 * fps
    w_left = smooth(0.5 + 0.12 * (contact[0].astype(float) - contact[1].astype(float)), 0.08 * fps)
    centre = smooth(w_left[:, None] * xz[0] + (1 - w_left[:, None]) * xz[1], sigma)
    body_yaw = smooth(0.5 * (yaw[0] + yaw[1]), sigma)
    target_y = smooth(0.5 * (ground[0] + ground[1]), sigma) + char.standing_pelvis_height()

    f0 = np.exp(0.0) * (1.0 - min_jerk(t / fade))              # start offsets fade out over `fade` s
    centre = centre + (state.pelvis[-1, [0, 2]] - centre[0]) * f0[:, None]
    body_yaw = body_yaw + (state.yaw[-1] - body_yaw[0]) * f0
    target_y = target_y + (state.pelvis[-1, 1] - target_y[0]) * f0

    hip = char.offsets["hip"]
    cap = np.full(N + 1, np.inf)
    for side in range(2):
        off = np.einsum("tij,j->ti", yaw_to_matrix(body_yaw), hip * (np.array([-1.0, 1, 1]) if side else 1.0))
        d = np.linalg.norm(centre + off[:, [0, 2]] - ankle[:, side, [0, 2]], axis=1)
        reach = np.sqrt(np.maximum((LEG_REACH * char.leg) ** 2 - d ** 2, 0.0))
        cap = np.minimum(cap, ankle[:, side, 1] + reach - hip[1])
    pelvis_y = np.minimum(smooth(np.minimum(target_y, cap), 0.06 * fps), cap)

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
        pitch=state.pitch[-1] * f0, lean=lean, ankle=ankle, foot_yaw=np.stack([yaw[0], yaw[1]], 1),
        foot_pitch=np.zeros((N + 1, 2)), arm_flex=arm_flex, arm_abd=abd, elbow=elbow)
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
