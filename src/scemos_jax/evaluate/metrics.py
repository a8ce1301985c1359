"""Evaluation metrics from first principles (definitions and units: docs/metrics.md).

Every function takes plain numpy arrays in the project's conventions (metres, y up, 22 joints,
feet 7/10 left and 8/11 right) and returns Python floats. No hidden scale factors: the only
constant is PFC's ×10⁴, which is part of EDGE's published definition.
"""

from __future__ import annotations

from typing import Optional, Sequence, Union

import numpy as np
import scipy.linalg

from scemos_jax.motion.resample import resample
from scemos_jax.skeleton import LEFT_FOOT, PELVIS, RIGHT_FOOT

EDGE_FPS = 30.0
FOOT_CONTACT_HEIGHT = {7: 0.10, 8: 0.10, 10: 0.05, 11: 0.05}  # m above the ground: ankles, toes

Motions = Union[np.ndarray, Sequence[np.ndarray]]


def _as_list(joints: Motions) -> list[np.ndarray]:
    if isinstance(joints, np.ndarray) and joints.ndim == 3:
        return [joints]
    return [np.asarray(j, dtype=np.float64) for j in joints]


# --- distribution metrics on evaluator embeddings ---------------------------------------------

def gaussian_stats(embeddings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (D,) and covariance (D, D) of (N, D) embeddings, in float64."""
    x = np.asarray(embeddings, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] < 2:
        raise ValueError(f"need (N >= 2, D) embeddings, got shape {x.shape}")
    return x.mean(axis=0), np.cov(x, rowvar=False)


def frechet_distance(mu1, sigma1, mu2, sigma2) -> float:
    """‖μ₁−μ₂‖² + Tr(Σ₁ + Σ₂ − 2(Σ₁Σ₂)^½), the Fréchet distance between two Gaussians.

    Tr((Σ₁Σ₂)^½) is the sum of the square roots of the eigenvalues of Σ₁^½ Σ₂ Σ₁^½, which is
    symmetric positive semi-definite: two symmetric eigendecompositions, no general matrix square
    root (whose interface SciPy changes) and no complex round-off to discard.
    """
    diff = np.asarray(mu1, np.float64) - np.asarray(mu2, np.float64)
    sigma1, sigma2 = np.asarray(sigma1, np.float64), np.asarray(sigma2, np.float64)
    w1, v1 = scipy.linalg.eigh(sigma1)
    root1 = (v1 * np.sqrt(np.clip(w1, 0.0, None))) @ v1.T
    inner = scipy.linalg.eigh(root1 @ sigma2 @ root1, eigvals_only=True)
    trace_covmean = np.sqrt(np.clip(inner, 0.0, None)).sum()
    value = diff @ diff + np.trace(sigma1) + np.trace(sigma2) - 2.0 * trace_covmean
    return float(max(value, 0.0))


def fid(embeddings_a: np.ndarray, embeddings_b: np.ndarray) -> float:
    """Fréchet distance between Gaussian fits of two sets of evaluator embeddings (unitless)."""
    return frechet_distance(*gaussian_stats(embeddings_a), *gaussian_stats(embeddings_b))


def diversity(embeddings: np.ndarray, num_pairs: int = 300, seed: int = 0) -> float:
    """Mean Euclidean distance between `num_pairs` random pairs of distinct embeddings (seeded)."""
    x = np.asarray(embeddings, dtype=np.float64)
    n = x.shape[0]
    if n < 2:
        raise ValueError("diversity needs at least 2 embeddings")
    rng = np.random.default_rng(seed)
    first = rng.integers(0, n, size=num_pairs)
    second = (first + rng.integers(1, n, size=num_pairs)) % n  # never pairs a sample with itself
    return float(np.linalg.norm(x[first] - x[second], axis=-1).mean())


# --- physical plausibility ----------------------------------------------------------------------

def _pfc_one(joints: np.ndarray) -> float:
    root = joints[:, PELVIS]
    velocity = root[1:] - root[:-1]
    accel = velocity[1:] - velocity[:-1]                   # (T-2, 3), per frame²
    accel[:, 1] = np.maximum(accel[:, 1], 0.0)             # EDGE: only upward acceleration counts
    accel = np.linalg.norm(accel, axis=-1)
    peak = accel.max(initial=0.0)
    if peak == 0.0:
        return 0.0
    accel = accel / peak
    feet = joints[:, list(LEFT_FOOT + RIGHT_FOOT)][:, :, [0, 2]]
    speed = np.linalg.norm(feet[2:] - feet[1:-1], axis=-1)  # (T-2, 4) horizontal, metres per frame
    left = np.minimum(speed[:, 0], speed[:, 1])
    right = np.minimum(speed[:, 2], speed[:, 3])
    return float((left * right * accel).mean())


def pfc(joints: Motions, fps: float) -> float:
    """EDGE's physical foot contact score (×10⁴), on joints resampled to 30 fps.

    joints: (N, T, 22, 3) or a list of (T, 22, 3) of different lengths, metres.
    """
    scores = []
    for seq in _as_list(joints):
        seq = np.asarray(seq, dtype=np.float64)
        if fps != EDGE_FPS:
            seq = resample(seq, fps, EDGE_FPS)
        if len(seq) < 3:
            raise ValueError(f"PFC needs at least 3 frames at 30 fps, got {len(seq)}")
        scores.append(_pfc_one(seq))
    return float(np.mean(scores) * 1e4)


def foot_skate(joints: Motions, fps: float, ground: Optional[Sequence[np.ndarray]] = None) -> float:
    """Mean horizontal speed (m/s) of foot joints while they touch the ground.

    A foot joint touches the ground in a frame when its height above the ground under it is below
    FOOT_CONTACT_HEIGHT (ankles 10 cm, toes 5 cm) in both frames of a step. `ground`: per sequence,
    (T, 4) ground heights under joints 7, 10, 8, 11 (e.g. from the scene's height map); default 0.
    Returns 0 when no foot touches the ground anywhere.
    """
    ids = list(LEFT_FOOT + RIGHT_FOOT)
    limit = np.array([FOOT_CONTACT_HEIGHT[i] for i in ids])
    speeds, counted = 0.0, 0
    for k, seq in enumerate(_as_list(joints)):
        feet = np.asarray(seq, dtype=np.float64)[:, ids]
        floor = np.zeros(feet.shape[:2]) if ground is None else np.asarray(ground[k], dtype=np.float64)
        touching = (feet[..., 1] - floor) < limit
        both = touching[1:] & touching[:-1]
        speed = np.linalg.norm(feet[1:, :, [0, 2]] - feet[:-1, :, [0, 2]], axis=-1) * fps
        speeds += float(speed[both].sum())
        counted += int(both.sum())
    return speeds / counted if counted else 0.0


# --- reconstruction -------------------------------------------------------------------------------

def _same_shape(pred, target) -> tuple[np.ndarray, np.ndarray]:
    """Both as float64 arrays; a ValueError when their shapes differ."""
    pred, target = np.asarray(pred, np.float64), np.asarray(target, np.float64)
    if pred.shape != target.shape:
        raise ValueError(f"shapes differ: {pred.shape} vs {target.shape}")
    return pred, target


def mpjpe_mm(pred: np.ndarray, target: np.ndarray) -> float:
    """Mean per-joint position error in millimetres, world frame, no alignment. (..., 22, 3)."""
    pred, target = _same_shape(pred, target)
    return float(np.linalg.norm(pred - target, axis=-1).mean() * 1e3)


def mpjpe_local_mm(pred: np.ndarray, target: np.ndarray) -> float:
    """MPJPE of the pose alone: joints relative to the pelvis (joint 0) of their own frame, no
    rotation alignment, millimetres. (..., 22, 3). With `root_drift_mm` it splits `mpjpe_mm` into
    what the body does and where the root went."""
    pred, target = _same_shape(pred, target)
    return mpjpe_mm(pred - pred[..., :1, :], target - target[..., :1, :])


def root_drift_mm(pred: np.ndarray, target: np.ndarray) -> float:
    """Mean horizontal (x, z) distance between the two pelvis trajectories, millimetres. (..., 22, 3)."""
    pred, target = _same_shape(pred, target)
    return float(np.linalg.norm((pred[..., 0, :] - target[..., 0, :])[..., [0, 2]], axis=-1).mean() * 1e3)


def mpjve_mm(pred: np.ndarray, target: np.ndarray) -> float:
    """Mean per-joint velocity error in millimetres per frame: ‖Δpred − Δtarget‖ over (..., T, 22, 3)."""
    pred, target = _same_shape(pred, target)
    dp = np.diff(pred, axis=-3)
    dt = np.diff(target, axis=-3)
    return float(np.linalg.norm(dp - dt, axis=-1).mean() * 1e3)


# --- scene interaction (capsule body, docs/metrics.md) ------------------------------------------

CONTACT_DISTANCE = 0.05  # m: a capsule within 5 cm of the target object's surface touches it
GOAL_DISTANCE = 0.5      # m: pelvis within this of the target's affordance area at the last frame


def penetration_cm(joints: Motions, sdfs: Sequence, samples_per_capsule: int = 5) -> tuple[float, float]:
    """(mean, max) penetration depth in cm of the capsule body into the scene.

    joints: motions (T, 22, 3) metres; sdfs: per motion, a signed distance function of its scene
    ((N, 3) points -> (N,) metres, negative inside). Per frame the depth is the deepest capsule
    sample, max(0, radius − sdf); the mean runs over every frame of every motion, the max too.
    """
    from scemos_jax.body.capsules import penetration_depth

    motions = _as_list(joints)
    if len(motions) != len(sdfs):
        raise ValueError(f"{len(motions)} motions but {len(sdfs)} scene distance functions")
    depths = np.concatenate([penetration_depth(m, f, samples_per_capsule) for m, f in zip(motions, sdfs)])
    if depths.size == 0:
        raise ValueError("penetration needs at least one frame")
    return float(depths.mean() * 100.0), float(depths.max() * 100.0)


def contact(joints: Motions, fps: float, cases: Sequence[Optional[dict]]) -> tuple[Optional[float], int]:
    """(fraction, interaction frames): the share of interaction frames whose body touches the target.

    cases: per motion None (no interaction asked) or {"action": sit|lie|step_up, "height": m of the
    affordance surface, "object": trimesh of the target object}. Interaction frames follow
    `interaction.interaction_frames`; a frame touches when the capsule body comes within 5 cm of the
    object's surface. Pooled over all interaction frames of all motions; None when there are none.
    """
    touching, total = 0, 0
    for seq, case in zip(_as_list(joints), cases):
        if case is not None:
            k, n = contact_counts(seq, fps, case)
            touching, total = touching + k, total + n
    return (touching / total if total else None), total


def contact_counts(joints: np.ndarray, fps: float, case: dict) -> tuple[int, int]:
    """(touching frames, interaction frames) of one motion (T, 22, 3) for a `contact` case dict."""
    from scemos_jax.evaluate.interaction import body_object_clearance, interaction_frames

    frames = interaction_frames(joints, fps, case["action"], float(case["height"]))
    if not frames.any():
        return 0, 0
    gap = body_object_clearance(joints[frames], case["object"])
    return int((gap <= CONTACT_DISTANCE).sum()), int(frames.sum())


def goal_reach(joints: Motions, cases: Sequence[Optional[dict]]) -> tuple[Optional[float], int]:
    """(fraction, cases counted): motions whose last frame is at the target and in the asked posture.

    cases: per motion None (no target) or {"action", "height" (m or None), "center" [x, z], "size"
    [w, d], "yaw"}: the target's affordance area (or its bounding-box footprint when it has no
    affordance for the action). Reached: the last frame's pelvis is within 0.5 m of that area and,
    for sit / lie / step_up, `interaction.posture_ok` holds there. None when no case has a target.
    """
    from scemos_jax.evaluate.interaction import posture_ok, rectangle_distance

    reached, counted = 0, 0
    for seq, case in zip(_as_list(joints), cases):
        if case is None:
            continue
        counted += 1
        last = seq[-1:]
        near = rectangle_distance(last[0, PELVIS][[0, 2]], case["center"], case["size"], float(case["yaw"]))
        ok = near <= GOAL_DISTANCE
        if case.get("height") is not None:
            ok = ok and bool(posture_ok(last, case["action"], float(case["height"]))[0])
        reached += int(ok)
    return (reached / counted if counted else None), counted


# --- strict on-target success and collisions (docs/metrics.md) ----------------------------------

COLLISION_DEPTH = 0.05  # m: deeper than this (2.5 voxels, past soft seat and floor contact) collides


def on_target_ok(joints: np.ndarray, spec: dict) -> bool:
    """The strict on-target rule of one motion (T, 22, 3) for spec {"action", "height", "center",
    "size", "yaw", "object"} (cases.on_target_spec), judged at the last frame (and the first for
    the actions that leave a surface):

    sit: pelvis over the seat rectangle, h <= pelvis y <= h + 0.3 m, the body touching the object;
    lie: pelvis over the lie rectangle, trunk within 30 deg of horizontal, touching;
    step_up: both ankles over the step top and above it;
    stand_up / get_up: seated / lying on the surface at the first frame, standing at the last;
    step_down: on the step at the first frame, neither ankle over its top at the last.
    """
    from scemos_jax.evaluate import interaction as it

    j = np.asarray(joints, np.float64)
    first, last = j[0], j[-1]
    action, h = spec["action"], float(spec["height"])
    if action == "sit":
        return bool(it.over_area(last[PELVIS, [0, 2]], spec) and h <= last[PELVIS, 1] <= h + it.ON_SEAT_ABOVE
                    and it.touches(last, spec["object"], CONTACT_DISTANCE))
    if action == "lie":
        return bool(it.over_area(last[PELVIS, [0, 2]], spec) and it.trunk_tilt_deg(last) <= it.LYING_TRUNK_DEG
                    and it.touches(last, spec["object"], CONTACT_DISTANCE))
    if action == "step_up":
        return it.on_step(last, spec)
    if action in ("stand_up", "get_up"):
        before = "sit" if action == "stand_up" else "lie"
        return bool(it.posture_ok(first[None], before, h)[0] and it.standing(last))
    if action == "step_down":
        return bool(it.on_step(first, spec) and not it.over_area(last[list(it.ANKLES)][:, [0, 2]], spec).any())
    raise ValueError(f"no on-target rule for action {action!r}")


def on_target(joints: Motions, specs: Sequence[Optional[dict]]) -> tuple[Optional[float], int]:
    """(fraction, cases counted) of motions passing `on_target_ok`; specs None are not counted."""
    results = [on_target_ok(seq, spec) for seq, spec in zip(_as_list(joints), specs) if spec is not None]
    return (float(np.mean(results)) if results else None), len(results)


def colliding_frames(joints: np.ndarray, sdf, depth: Optional[np.ndarray] = None) -> np.ndarray:
    """(T,) bool: frames of one motion whose capsule body is more than 5 cm inside a solid (a wall,
    furniture, the floor) or whose pelvis is outside the room (no solid under it, `sdf.outside`).
    sdf: a scene.sdf.VoxelSDF; depth: the motion's per-frame penetration (m) when already known."""
    from scemos_jax.body.capsules import penetration_depth

    j = np.asarray(joints, np.float64)
    if depth is None:
        depth = penetration_depth(j, sdf)
    return (np.asarray(depth) > COLLISION_DEPTH) | sdf.outside(j[:, PELVIS][:, [0, 2]])


def collision_share(joints: Motions, sdfs: Sequence) -> float:
    """Share of all frames of all motions that collide (`colliding_frames`), a fraction."""
    flags = np.concatenate([colliding_frames(m, f) for m, f in zip(_as_list(joints), sdfs)])
    if flags.size == 0:
        raise ValueError("collision share needs at least one frame")
    return float(flags.mean())
