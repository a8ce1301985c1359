"""Where each foot is, frame by frame, for a list of footsteps.

A planted foot does not slide: before a stride its heel peels off the floor about the toe (the toe
joint stays put), then the foot lifts clear, glides forward at a near-steady speed, pitches back
flat and lands straight down. Heel-off is what lets the pelvis travel at a steady speed: without
it the trailing leg could not reach its foot once the pelvis has passed the midpoint.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from scemos_jax.sources.procedural.character import Character
from scemos_jax.sources.procedural.motion_curves import glide, min_jerk, nearest_angle, window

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


def _heel_lift(char: Character, angle):
    """(forward, up) ankle displacement, m, when a flat foot lifts its heel by `angle` about the
    toe (the rig's foot frame rotated by foot_pitch = -angle, in closed form)."""
    _, oy, oz = char.offsets["toe"]
    c, s = np.cos(angle), np.sin(angle)
    return oz * (1.0 - c) - s * oy, oy * (1.0 - c) + s * oz


def _toe_pivot(char: Character, yaw, angle) -> np.ndarray:
    """(..., 3) world ankle displacement of a heel lift by `angle` of a foot facing `yaw`."""
    fwd, up = _heel_lift(char, angle)
    return np.stack(np.broadcast_arrays(fwd * np.sin(yaw), up, fwd * np.cos(yaw)), -1)


_HEEL_ANGLES = np.radians(np.arange(0.0, np.degrees(HEEL_MAX) + 1e-9, 2.5))


def heel_angle(char: Character, flat_ankle: np.ndarray, yaw: float, hip: np.ndarray) -> float:
    """The smallest heel-off (<= HEEL_MAX) that brings the ankle of a flat foot facing `yaw`
    within HEEL_REACH of the leg's length from `hip` (3,)."""
    d = hip - flat_ankle
    along = d[0] * np.sin(yaw) + d[2] * np.cos(yaw)
    fwd, up = _heel_lift(char, _HEEL_ANGLES)
    dist2 = (along - fwd) ** 2 + (d[0] ** 2 + d[2] ** 2 - along ** 2) + (d[1] - up) ** 2
    ok = dist2 <= (HEEL_REACH * char.leg) ** 2
    return float(_HEEL_ANGLES[int(np.argmax(ok))] if ok.any() else HEEL_MAX)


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
    pelvis_up = char.standing_pelvis_height()
    for side in range(2):
        xz[side] = feet[side]["xz"]
        sole[side] = ground[side] = feet[side]["ground"]
        yaw[side] = feet[side]["yaw"]
    for st, t0 in zip(steps, starts):
        k, prev, to = st.side, current[st.side], np.asarray(st.xz, np.float64)
        a, b = np.searchsorted(t, t0, "right"), np.searchsorted(t, t0 + swing, "left")   # frames in the swing
        s = (t[a:b] - t0) / swing
        new_yaw = nearest_angle(st.yaw, prev["yaw"])
        h = glide(window(s, HORIZONTAL_LAG, 1.0 - HORIZONTAL_LAG))
        xz[k, a:b] = prev["xz"] + (to - prev["xz"]) * h[:, None]
        yaw[k, a:b] = prev["yaw"] + (new_yaw - prev["yaw"]) * h
        sole[k, a:b] = swing_height(s, prev["ground"], st.ground, clearance)
        ground[k, a:b] = prev["ground"] + (st.ground - prev["ground"]) * h
        planted[k, a:b] = False
        xz[k, b:], yaw[k, b:], sole[k, b:], ground[k, b:] = to, new_yaw, st.ground, st.ground
        # Heel-off before a forward step, as far as the leg needs to reach its foot at toe-off.
        f = (np.sin(prev["yaw"]), np.cos(prev["yaw"]))
        angle = 0.0
        if (to[0] - prev["xz"][0]) * f[0] + (to[1] - prev["xz"][1]) * f[1] > 0:
            hx, hy, hz = char.offsets["hip"] * (-1.0 if k else 1.0, 1.0, 1.0)
            i0 = min(a, len(t) - 1)
            hip = np.array([pelvis_xz[i0, 0] + hx * f[1] + hz * f[0], prev["ground"] + pelvis_up + hy,
                            pelvis_xz[i0, 1] - hx * f[0] + hz * f[1]])
            flat = np.array([prev["xz"][0], prev["ground"] + char.ankle_height, prev["xz"][1]])
            angle = heel_angle(char, flat, prev["yaw"], hip)
        h0 = max(landed[k], t0 - HEEL_TIME * step_time)
        p0 = np.searchsorted(t, h0, "right")
        heel[k, p0:a] = angle * min_jerk((t[p0:a] - h0) / max(t0 - h0, 1e-9))
        heel[k, a:b] = angle * (1.0 - min_jerk(window(s, *PITCH_RETURN)))
        # The ankle glides from where heel-off left it, so it never slips back as the foot flattens.
        lift_xz[k, a:b] = _toe_pivot(char, prev["yaw"], angle)[[0, 2]] * (1.0 - h)[:, None]
        current[k] = {"xz": to, "ground": float(st.ground), "yaw": new_yaw}
        landed[k] = t0 + swing
    ankle = np.zeros((len(t), 2, 3))
    for side in range(2):
        flat = np.stack([xz[side, :, 0], sole[side] + char.ankle_height, xz[side, :, 1]], 1)
        pivot = _toe_pivot(char, yaw[side], heel[side])   # planted: the toe stays where a flat foot puts it
        swinging = ~planted[side]
        pivot[swinging, 0], pivot[swinging, 2] = lift_xz[side, swinging, 0], lift_xz[side, swinging, 1]
        ankle[:, side] = flat + pivot
    return FootTracks(ankle, yaw.T.copy(), -heel.T, xz, ground, planted)
