"""Per-case inputs of the scene metrics: the target's affordance area, its surface height, its mesh,
the case's stratum (navigation, at target, in place) and where its annotation ends."""

from __future__ import annotations

import numpy as np

from scemos_jax.evaluate.interaction import INTERACTIONS, object_mesh, rectangle_distance

# The surface each action's strict on-target rule is judged on (stand_up / get_up / step_down
# leave the surface their counterpart reaches).
ON_TARGET_SURFACE = {"sit": "seat", "lie": "lie", "step_up": "step", "stand_up": "seat", "get_up": "lie",
                     "step_down": "step"}
IN_PLACE_ACTIONS = ("stand_up", "get_up", "step_down")  # the target is where the body already is
STRATA = ("navigation", "at target", "in place")
NAVIGATION_DISTANCE = 1.0  # m from the target area at the start: farther is a navigation case


def goal_spec(scene, case: dict) -> dict | None:
    """{"action", "height", "center", "size", "yaw"} of the case's target, or None without a target.

    The area is the affordance the action uses (seat, lie, step) when the object has it, else the
    object's bounding-box footprint with no posture (height None)."""
    if case.get("target") is None:
        return None
    obj = scene.object(int(case["target"]))
    kind = INTERACTIONS.get(case["action"])
    aff = obj.affordances.get(kind) if kind else None
    if aff is not None:
        return {"action": case["action"], "height": float(aff["height"]), "center": list(aff["center"]),
                "size": list(aff["size"]), "yaw": float(aff.get("yaw", 0.0))}
    lo, hi = obj.bbox_min, obj.bbox_max
    return {"action": case["action"], "height": None, "center": [(lo[0] + hi[0]) / 2, (lo[2] + hi[2]) / 2],
            "size": [hi[0] - lo[0], hi[2] - lo[2]], "yaw": 0.0}


def contact_spec(scene, case: dict) -> dict | None:
    """{"action", "height", "object"} for an interaction case (sit / lie / step_up on a target that
    has the affordance), else None."""
    spec = goal_spec(scene, case)
    if spec is None or spec["height"] is None:
        return None
    return {"action": spec["action"], "height": spec["height"], "object": object_mesh(scene.raw, int(case["target"]))}


def on_target_spec(scene, case: dict) -> dict | None:
    """{"action", "height", "center", "size", "yaw", "object"}: the surface the strict on-target rule
    of the case's action is judged on (metrics.on_target_ok), or None (no target, an action without
    such a rule, or a target without that surface)."""
    kind = ON_TARGET_SURFACE.get(case.get("action"))
    if case.get("target") is None or kind is None:
        return None
    aff = scene.object(int(case["target"])).affordances.get(kind)
    if aff is None:
        return None
    return {"action": case["action"], "height": float(aff["height"]), "center": list(aff["center"]),
            "size": list(aff["size"]), "yaw": float(aff.get("yaw", 0.0)),
            "object": object_mesh(scene.raw, int(case["target"]))}


def annotation_end(ds, case: dict) -> list[float]:
    """[x, z] metres: the ground-truth root at the last frame of the case's annotation (the true end of
    what the text asks for: the oracle row's goal and what the goal head is scored against)."""
    joints = ds.sequence(case["sequence"]).joints
    last = min(int(case["capture"][1]), len(joints)) - 1
    return [float(joints[last, 0, 0]), float(joints[last, 0, 2])]


def stratum(scene, case: dict) -> tuple[str, float | None]:
    """(stratum, start distance m to the target area or None): "in place" without a target or for
    an action that starts on it (stand_up, get_up, step_down); else "navigation" when the start is
    more than 1 m from the target area (goal_spec), "at target" otherwise."""
    spec = goal_spec(scene, case)
    if spec is None:
        return "in place", None
    d = float(rectangle_distance(np.asarray(case["start"], np.float64), spec["center"], spec["size"], spec["yaw"]))
    if case["action"] in IN_PLACE_ACTIONS:
        return "in place", d
    return ("navigation" if d > NAVIGATION_DISTANCE else "at target"), d
