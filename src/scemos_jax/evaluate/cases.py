"""Per-case inputs of the scene metrics: the target's affordance area, its surface height, its mesh."""

from __future__ import annotations

from scemos_jax.evaluate.interaction import INTERACTIONS, object_mesh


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
