"""Gait figures of a motion and the ranges a person's walk falls in (docs/synthetic_motions.md).

Everything is measured from the joints alone, so the same figures describe any dataset. A foot is
planted while its ankle or its toe joint is still (slower than STANCE_SPEED: the toe stays down
while the heel rises, the heel comes down first); a stride runs from one foot's strike to its
next; a stride counts as walking when the pelvis, averaged over half a second, moves faster than
WALK_SPEED all through it (the steady part of a walk, not its first and last steps).
"""

from __future__ import annotations

import numpy as np

from scemos_jax.skeleton import LEFT_FOOT, PELVIS, RIGHT_FOOT

WALK_SPEED = 0.5          # m/s, pelvis speed over half a second above which frames walk
STANCE_SPEED = 0.2        # m/s, speed of the ankle or toe joint below which a foot is planted
MIN_WALK_DISTANCE = 1.0   # m the pelvis travels during a span annotated "walk"

# (low, high) of each figure for a person walking (gait studies); a sequence outside is rejected.
RANGES = {
    "speed": (0.6, 1.8),              # m/s, mean pelvis speed over a stride
    "cadence": (1.2, 2.4),            # steps/s
    "stance_share": (0.55, 0.70),     # fraction of a stride the foot is planted
    "pelvis_variation": (0.05, 0.15), # std / mean of the pelvis speed within a stride (a glide is not a gait either)
    "swing_time": (0.30, 0.50),       # s
    "peak_foot_ratio": (2.5, 4.5),    # peak swing-foot speed / walking speed (4-5 m/s at 1.2 m/s)
}
UNITS = {"speed": ("m/s", 1.0), "cadence": ("steps/s", 1.0), "stance_share": ("%", 100.0),
         "pelvis_variation": ("%", 100.0), "swing_time": ("s", 1.0), "peak_foot_ratio": ("x", 1.0)}


def _speed(x: np.ndarray, fps: float, axes=(0, 2)) -> np.ndarray:
    """(T, 3) -> (T,) speed over `axes` (horizontal by default), central differences, m/s."""
    return np.linalg.norm(np.gradient(x[:, list(axes)], axis=0), axis=-1) * fps


def walking_frames(joints: np.ndarray, fps: float) -> np.ndarray:
    """(T,) bool: the pelvis moves faster than WALK_SPEED over the half second around the frame."""
    p = np.asarray(joints, np.float64)[:, PELVIS, [0, 2]]
    h = max(1, int(round(0.25 * fps)))
    ahead, behind = np.r_[p[h:], np.repeat(p[-1:], h, 0)], np.r_[np.repeat(p[:1], h, 0), p[:-h]]
    return np.linalg.norm(ahead - behind, axis=-1) * fps / (2 * h) > WALK_SPEED


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) of every run of True."""
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def strides(joints: np.ndarray, fps: float) -> dict[str, np.ndarray]:
    """Per-stride figures of every walking stride of both feet: arrays speed (m/s), cadence
    (steps/s), stance_share, pelvis_variation, swing_time (s), peak_foot_speed (m/s),
    peak_foot_ratio. joints (T, 22, 3) metres."""
    j = np.asarray(joints, np.float64)
    pelvis_speed = _speed(j[:, PELVIS], fps)
    walking = walking_frames(j, fps)
    rows = []
    for ankle, toe in (LEFT_FOOT, RIGHT_FOOT):
        foot_speed = _speed(j[:, ankle], fps, (0, 1, 2))
        planted = (foot_speed < STANCE_SPEED) | (_speed(j[:, toe], fps, (0, 1, 2)) < STANCE_SPEED)
        strikes = np.flatnonzero(planted[1:] & ~planted[:-1]) + 1
        for a, b in zip(strikes[:-1], strikes[1:]):
            if not walking[a:b].all():
                continue
            v = pelvis_speed[a:b]
            trend = np.polyval(np.polyfit(np.arange(b - a), v, 1), np.arange(b - a))
            swing = int(np.count_nonzero(~planted[a:b]))
            rows.append((v.mean(), 2 * fps / (b - a), 1 - swing / (b - a), np.std(v - trend) / v.mean(),
                         swing / fps, foot_speed[a:b].max()))
    cols = np.array(rows, np.float64).reshape(-1, 6).T
    out = dict(zip(("speed", "cadence", "stance_share", "pelvis_variation", "swing_time", "peak_foot_speed"), cols))
    out["peak_foot_ratio"] = out["peak_foot_speed"] / np.maximum(out["speed"], 1e-9)
    return out


def path_length(pelvis_xz: np.ndarray, fps: float) -> float:
    """Horizontal distance (m) a pelvis track (T, 2) covers, sampled every half second (sway and
    breathing do not add up)."""
    step = max(1, int(round(0.5 * fps)))
    idx = np.r_[np.arange(0, len(pelvis_xz) - 1, step), len(pelvis_xz) - 1]
    return float(np.linalg.norm(np.diff(np.asarray(pelvis_xz, np.float64)[idx], axis=0), axis=-1).sum())


def walk_distances(joints: np.ndarray, fps: float, annotations) -> list[float]:
    """path_length of the pelvis during each annotation whose action is "walk"."""
    p = np.asarray(joints)[:, PELVIS, [0, 2]]
    return [path_length(p[a.start:a.end], fps) for a in annotations if a.action == "walk"]


def gait_figures(joints: np.ndarray, fps: float, annotations=()) -> dict:
    """Means over the walking strides of one motion (None where it has none), the number of
    strides and of walk spans (walking frames for a second or more), and the distance of each
    "walk" annotation."""
    s = strides(joints, fps)
    n = len(s["speed"])
    figures = {k: (float(np.mean(s[k])) if n else None) for k in (*RANGES, "peak_foot_speed")}
    spans = [b - a for a, b in _runs(walking_frames(joints, fps)) if b - a >= fps]
    figures.update(strides=n, walk_spans=len(spans),
                   walk_distances=walk_distances(joints, fps, annotations))
    return figures


def gait_problems(figures: dict) -> list[str]:
    """Each figure outside its RANGES, and each "walk" annotation shorter than MIN_WALK_DISTANCE."""
    problems = []
    for k, (lo, hi) in RANGES.items():
        v = figures.get(k)
        if v is not None and not lo <= v <= hi:
            unit, scale = UNITS[k]
            problems.append(f"gait {k} {v * scale:.2f} {unit} outside {lo * scale:g}..{hi * scale:g} {unit}")
    short = [d for d in figures.get("walk_distances", []) if d < MIN_WALK_DISTANCE]
    if short:
        problems.append(f"a walk annotation covers {min(short):.2f} m (at least {MIN_WALK_DISTANCE:g} m)")
    return problems
