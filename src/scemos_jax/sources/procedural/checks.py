"""Quality rules every generated sequence must pass; the generator rejects (does not write) a
sequence that breaks one, and the tests assert the same functions.

Thresholds (docs/synthetic_motions.md): foot sliding in contact < 1 cm/s mean, bone-length drift
< 1e-5 m, capsule penetration of furniture and walls <= PENETRATION_TOL, no joint below the floor
or inside a solid, while seated the capsule body touching the seat, and a person's gait
(gait.py: stance share, pelvis speed within a stride, swing, cadence, speed, walks that walk).
"""

from __future__ import annotations

import numpy as np

from scemos_jax.body.capsules import CAPSULE_NAMES, capsule_clearance
from scemos_jax.skeleton import FOOT_JOINTS, PARENTS
from scemos_jax.sources.procedural.gait import gait_figures, gait_problems

MAX_FOOT_SLIDE = 0.01         # m/s, mean horizontal speed of feet in contact
MAX_BONE_DRIFT = 1e-5         # m
PENETRATION_TOL = 1e-4        # m; float32 storage rounds positions by ~1e-7 m, so anything above is real
CONTACT_HEIGHT = 0.02         # m above a foot joint's flat-standing height: that joint is in contact
SEAT_CONTACT = 0.02           # m, capsule surface to seat surface that counts as sitting contact
_SEAT_CAPSULES = tuple(CAPSULE_NAMES.index(n) for n in ("pelvis", "left_thigh", "right_thigh"))


def bone_lengths(joints: np.ndarray) -> np.ndarray:
    """(T, 22, 3) -> (T, 21) length of each bone (joint to its parent), metres."""
    j = np.asarray(joints, np.float64)
    return np.linalg.norm(j[:, 1:] - j[:, PARENTS[1:]], axis=-1)


def bone_drift(joints: np.ndarray) -> float:
    """Largest change of any bone length from its first-frame value, metres."""
    b = bone_lengths(joints)
    return float(np.max(np.abs(b - b[:1])))


def foot_contacts(joints: np.ndarray, surface_height, rest_heights: np.ndarray) -> np.ndarray:
    """(T, 4) bool: foot joint FOOT_JOINTS[k] is within CONTACT_HEIGHT of its flat-standing height
    `rest_heights[k]` (m) above the surface under it (`surface_height`: (N, 2) x, z -> (N,) y)."""
    j = np.asarray(joints, np.float64)[:, list(FOOT_JOINTS)]
    ground = np.asarray(surface_height(j[..., [0, 2]].reshape(-1, 2))).reshape(j.shape[:2])
    return (j[..., 1] - ground) < np.asarray(rest_heights)[None] + CONTACT_HEIGHT


def foot_slide(joints: np.ndarray, fps: float, contacts: np.ndarray) -> float:
    """Mean horizontal speed (m/s) of foot joints over the frame pairs where they are in contact
    at both ends; 0 when there are none."""
    j = np.asarray(joints, np.float64)[:, list(FOOT_JOINTS)]
    v = np.linalg.norm(np.diff(j[..., [0, 2]], axis=0), axis=-1) * fps
    both = contacts[1:] & contacts[:-1]
    return float(v[both].mean()) if both.any() else 0.0


def check_sequence(joints, fps: float, sdf_fn, surface_height, rest_heights, seated=(), annotations=()) -> list[str]:
    """All rule violations of one sequence (empty = accept).

    joints (T, 22, 3) world metres; sdf_fn (N, 3) -> (N,) signed distance to every solid;
    surface_height (N, 2) -> (N,); rest_heights (4,) flat-standing heights of FOOT_JOINTS;
    seated: (start, end, seat_height) frame ranges in which the body must touch the seat;
    annotations: the sequence's Annotations (each "walk" must cover gait.MIN_WALK_DISTANCE).
    """
    j = np.asarray(joints, np.float64)
    problems = []
    if not np.all(np.isfinite(j)):
        return ["joints contain NaN or inf"]
    drift = bone_drift(j)
    if drift >= MAX_BONE_DRIFT:
        problems.append(f"bone lengths drift by {drift:.2e} m (limit {MAX_BONE_DRIFT:.0e})")
    slide = foot_slide(j, fps, foot_contacts(j, surface_height, rest_heights))
    if slide >= MAX_FOOT_SLIDE:
        problems.append(f"feet slide at {slide * 100:.2f} cm/s in contact (limit {MAX_FOOT_SLIDE * 100:.0f} cm/s)")
    clearance = capsule_clearance(j, sdf_fn)                      # (T, C), computed once
    depth = np.maximum(-clearance.min(axis=1), 0.0)
    if depth.max() > PENETRATION_TOL:
        t = int(np.argmax(depth))
        problems.append(f"capsules penetrate the scene by {depth.max() * 100:.2f} cm at frame {t}")
    low = j[..., 1].min()
    if low < -PENETRATION_TOL:
        problems.append(f"a joint is {-low * 100:.2f} cm below the floor")
    inside = np.asarray(sdf_fn(j.reshape(-1, 3))).min()
    if inside < 0:
        problems.append(f"a joint is inside a solid by {-inside * 100:.2f} cm")
    for start, end, _ in seated:
        clear = clearance[start:end][:, list(_SEAT_CAPSULES)].min(axis=1)
        if len(clear) and clear.max() > SEAT_CONTACT:
            problems.append(f"no seat contact in frames {start}..{end} (gap {clear.max() * 100:.1f} cm)")
    return problems + gait_problems(gait_figures(j, fps, annotations))
