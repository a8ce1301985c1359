"""The goal a goal-input planner (model.goal_input) is given at each BEV capture.

The planner reads the goal as (left m, forward m) in the body frame of the pose the chunk starts
at, the convention of `features/planner_samples.span_goal` (the true span end in training) and
`motion.trajectory.body_from_world`. At every capture the loop
turns the goal into the CURRENT pose's frame (closed loop) from one of two sources:
- "head" (default): the planner's goal head reads the capture's own BEV and text (`locate`);
- "oracle": a world-frame target (x, z) per motion, given by the caller (the evaluation's
  "SceMoS, oracle goal" row, `scemos generate --goal X,Z`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from scemos_jax.errors import ScemosError
from scemos_jax.motion.trajectory import body_from_world, world_from_body  # noqa: F401 (the loop's and evaluation's)


def check_targets(planner: Any, targets: Any, batch: int) -> np.ndarray | None:
    """The oracle targets (B, 2) world metres as float64, or None for the goal head's estimates;
    a one-line error where the planner cannot take what was (not) given."""
    goal_input = bool(getattr(planner, "goal_input", False))
    if targets is None:
        if goal_input and not bool(getattr(planner, "predict_goal", False)):
            raise ScemosError("this planner is conditioned on a goal (model.goal_input) but has no goal head to "
                              "estimate it (model.loss.goal_weight = 0): give a goal (goal_targets, --goal X,Z)")
        return None
    if not goal_input:
        raise ScemosError("a goal was given but this planner has no goal input (model.goal_input is false)")
    targets = np.asarray(targets, np.float64)
    if targets.shape != (batch, 2) or not np.isfinite(targets).all():
        raise ScemosError(f"goal_targets must be {batch} finite world (x, z) pairs, got shape {targets.shape}")
    return targets


def capture_goal(pose: np.ndarray, targets: np.ndarray | None, estimate: np.ndarray | None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(body-frame goal (B, 2) float32 for the planner, the same in world (x, z) (B, 2) float64) at
    pose (B, 3): from the oracle `targets` (B, 2) world, else from the head's `estimate` (B, 2) body."""
    if targets is not None:
        return body_from_world(pose, targets).astype(np.float32), np.asarray(targets, np.float64).copy()
    estimate = np.asarray(estimate, np.float64)
    return estimate.astype(np.float32), world_from_body(pose, estimate)
