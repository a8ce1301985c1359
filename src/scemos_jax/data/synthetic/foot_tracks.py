"""Where each foot is, frame by frame, for a list of footsteps.

A planted foot does not slide: before a stride its heel peels off the floor about the toe (the toe
joint stays put), then the foot lifts clear, glides forward at a near-steady speed, pitches back
flat and lands straight down. Heel-off is what lets the pelvis travel at a steady speed: without
it the trailing leg could not reach its foot once the pelvis has passed the midpoint.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from scemos_jax.data.synthetic.character import Character
from scemos_jax.data.synthetic.motion_curves import glide, min_jerk, nearest_angle, window
from scemos_jax.data.synthetic.motion_rig import body_frame
from scemos_jax.rotations import yaw_to_matrix
from scemos_jax.skeleton import yaw_forward

SWING_RISE = 0.35          # fraction of a swing spent rising to the apex (and, at its end, landing)
HORIZONTAL_LAG = 0.10      # fraction of a swing at each end in which the foot moves only vertically
HEEL_TIME = 0.5            # heel-off lasts this many step times before toe-off
HEEL_MAX = np.radians(70)  # steepest heel-off at toe-off (people: ~50-70 degrees)
HEEL_REACH = 0.975         # heel-off until the trailing leg reaches its ankle at this fraction of its length
PITCH_RETURN = (0.15, 0.6) # part of the swing in which the foot pitches back flat (after the toe is clear)


@dataclasses.dataclass
class FootTracks:
    """Per-frame tracks of both feet [left, right] over N+1 frames (frame 0 = the start state).

    ankle (N+1, 2, 3) ankle targets; yaw, pitch (N+1, 2) foot yaw and toes-up pitch (heel-off is
    negative); xz (2, N+1, 2) and ground (2, N+1) the flat-foot position and the surface under
    it; planted (2, N+1) True while the foot carries weight (heel-off included).
    """

    ankle: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray
    xz: np.ndarray
    ground: np.ndarray
    planted: np.ndarray


def swing_height(s: np.ndarray, y0: float, y1: float, clearance: float) -> np.ndarray:
    """Sole height over swing phase s in [0, 1]: up to `clearance` above the higher surface early,
    held while the foot crosses, and down late, so a foot never drags over an edge."""
    apex = max(y0, y1) + clearance
    up = y0 + (apex - y0) * min_jerk(s / SWING_RISE)
    down = apex + (y1 - apex) * min_jerk((s - (1.0 - SWING_RISE)) / SWING_RISE)
    return np.where(s < 0.5, up, down)


def _toe_pivot(char: Character, side: int, yaw, angle) -> np.ndarray:
    """(..., 3) ankle displacement when a flat foot of `yaw` lifts its heel by `angle` about the toe."""
    yaw, angle = np.atleast_1d(yaw), np.atleast_1d(angle)
    off = char.offsets["toe"] * (np.array([-1.0, 1.0, 1.0]) if side else 1.0)
    return (body_frame(yaw, np.zeros_like(angle)) - body_frame(yaw, -angle)) @ off


def heel_angle(char: Character, side: int, flat_ankle: np.ndarray, yaw: float, hip: np.ndarray) -> float:
    """The smallest heel-off (<= HEEL_MAX) that brings the ankle of a flat foot within HEEL_REACH
    of the leg's length from `hip` (3,)."""
    angles = np.radians(np.arange(0.0, np.degrees(HEEL_MAX) + 1e-9, 2.5))
    ankles = flat_ankle + _toe_pivot(char, side, np.full(len(angles), yaw), angles)
    ok = np.linalg.norm(ankles - hip, axis=1) <= HEEL_REACH * char.leg
    return float(angles[int(np.argmax(ok))] if ok.any() else HEEL_MAX)


def foot_tracks(char: Character, feet: list[dict], steps: list, t: np.ndarray, starts: np.ndarray,
                step_time: float, swing: float, clearance: float, pelvis_xz: np.ndarray) -> FootTracks:
    """Tracks for `steps` (locomotion.Step) from the planted `feet`; step i swings over
    [starts[i], starts[i] + swing] (s); t (N+1,) frame times; pelvis_xz (N+1, 2) where the pelvis
    will be (it sets how far each heel has to rise before toe-off)."""
    xz = np.zeros((2, len(t), 2))
    sole, yaw, ground, heel = (np.zeros((2, len(t))) for _ in range(4))
    planted = np.ones((2, len(t)), bool)
    lift_xz = np.zeros((2, len(t), 2))                          # heel-off displacement left over in a swing
    current = [dict(f) for f in feet]
    landed = [0.0, 0.0]                                        # when each foot last came down
    for side in range(2):
        xz[side] = feet[side]["xz"]
        sole[side] = ground[side] = feet[side]["ground"]
        yaw[side] = feet[side]["yaw"]
    for st, t0 in zip(steps, starts):
        k, prev = st.side, current[st.side]
        s = (t - t0) / swing
        during, after = (s > 0) & (s < 1), s >= 1
        new_yaw = nearest_angle(st.yaw, prev["yaw"])
        h = glide(window(s[during], HORIZONTAL_LAG, 1.0 - HORIZONTAL_LAG))
        xz[k, during] = prev["xz"] + (np.asarray(st.xz) - prev["xz"]) * h[:, None]
        yaw[k, during] = prev["yaw"] + (new_yaw - prev["yaw"]) * h
        sole[k, during] = swing_height(s[during], prev["ground"], st.ground, clearance)
        ground[k, during] = prev["ground"] + (st.ground - prev["ground"]) * h
        planted[k, during] = False
        xz[k, after], yaw[k, after], sole[k, after], ground[k, after] = st.xz, new_yaw, st.ground, st.ground
        # Heel-off before a forward step, as far as the leg needs to reach its foot at toe-off.
        i0 = min(int(np.searchsorted(t, t0)), len(t) - 1)
        hip_off = char.offsets["hip"] * (np.array([-1.0, 1.0, 1.0]) if k else 1.0)
        hip = (np.r_[pelvis_xz[i0, 0], prev["ground"] + char.standing_pelvis_height(), pelvis_xz[i0, 1]]
               + yaw_to_matrix(prev["yaw"]) @ hip_off)
        flat = np.r_[prev["xz"][0], prev["ground"] + char.ankle_height, prev["xz"][1]]
        forward = float(np.dot(np.asarray(st.xz) - prev["xz"], yaw_forward(prev["yaw"])))
        angle = heel_angle(char, k, flat, prev["yaw"], hip) if forward > 0 else 0.0
        h0 = max(landed[k], t0 - HEEL_TIME * step_time)
        peel = (t > h0) & (t <= t0)
        heel[k, peel] = angle * min_jerk((t[peel] - h0) / max(t0 - h0, 1e-9))
        heel[k, during] = angle * (1.0 - min_jerk(window(s[during], *PITCH_RETURN)))
        # The ankle glides from where heel-off left it, so it never slips back as the foot flattens.
        lift_xz[k, during] = _toe_pivot(char, k, prev["yaw"], angle)[0, [0, 2]] * (1.0 - h)[:, None]
        current[k] = {"xz": np.asarray(st.xz, np.float64), "ground": float(st.ground), "yaw": new_yaw}
        landed[k] = t0 + swing
    ankle = np.zeros((len(t), 2, 3))
    for side in range(2):
        flat = np.stack([xz[side, :, 0], sole[side] + char.ankle_height, xz[side, :, 1]], 1)
        pivot = _toe_pivot(char, side, yaw[side], heel[side])   # planted: the toe stays where a flat foot puts it
        swinging = ~planted[side]
        pivot[swinging, 0], pivot[swinging, 2] = lift_xz[side, swinging, 0], lift_xz[side, swinging, 1]
        ankle[:, side] = flat + pivot
    return FootTracks(ankle, yaw.T.copy(), -heel.T, xz, ground, planted)
