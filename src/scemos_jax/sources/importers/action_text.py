"""From an instruction's words to our action vocabulary and its target object (docs/trumans.md).

`infer_action(text)`: the first rule in `ACTION_RULES` whose pattern matches the lower-cased text
wins, so "walk to the sofa and sit down" is `sit` (the goal of the instruction, not the approach)
and "stand up from the bed" is `get_up` (leaving a lying pose). No match → `idle` (standing
still, reaching, manipulating objects).

`find_target(text, objects, point)`: the object label mentioned **earliest** in the text (whole
words, singular or plural), and among the scene's objects with that label the one whose box
centre is nearest (horizontally) to `point` (the pelvis at the end of the annotation); None when
no label of the scene is mentioned.
"""

from __future__ import annotations

import re
from typing import Optional, Sequence

import numpy as np

from scemos_jax.dataset.types import ACTIONS, SceneObject

# (action, regular expression on the lower-cased text), tried in this order.
ACTION_RULES = (
    ("get_up", r"\b(get|gets|getting|stand|stands|standing|rise|rises)\s+up\b.*\b(bed|lying)\b|\bget(s|ting)? out of (the )?bed\b"),
    ("stand_up", r"\b(stand|stands|standing|get|gets|getting|rise|rises)\s+up\b|\brises?\b"),
    ("lie", r"\b(lie|lies|lying|lay|lays|laying)\b"),
    ("sit", r"\b(sit|sits|sitting|sat|seat|seated)\b"),
    ("step_down", r"\bstep(s|ping)?\s+(down|off)\b|\b(climb|climbs|get|gets|jump|jumps)\s+(down|off)\b"),
    ("step_up", r"\bstep(s|ping)?\s+(up|onto|on)\b|\b(climb|climbs|climbing)\b"),
    ("turn", r"\b(turn|turns|turning)\b"),
    ("walk", r"\b(walk|walks|walking|go|goes|going|move|moves|moving|approach|approaches|run|runs|running|"
             r"head|heads|come|comes|wander|wanders|stroll|strolls|jog|jogs)\b"),
)
DEFAULT_ACTION = "idle"
assert all(a in ACTIONS for a, _ in ACTION_RULES) and DEFAULT_ACTION in ACTIONS

_COMPILED = tuple((a, re.compile(p)) for a, p in ACTION_RULES)


def infer_action(text: str) -> str:
    """One of `scemos_jax.dataset.types.ACTIONS` for an instruction (the first matching rule)."""
    lower = str(text).lower()
    for action, pattern in _COMPILED:
        if pattern.search(lower):
            return action
    return DEFAULT_ACTION


def _mention(text: str, label: str) -> Optional[int]:
    """Character position of the first whole-word mention of `label` (or its plural) in `text`."""
    words = re.escape(label.lower()).replace(r"\ ", r"[\s_-]+")
    match = re.search(rf"\b{words}(s|es)?\b", text)
    return match.start() if match else None


def find_target(text: str, objects: Sequence[SceneObject], point: Optional[np.ndarray] = None) -> Optional[int]:
    """Instance id of the object the text names (see the module docstring), or None.

    point: (3,) metres, used to choose among several objects with the mentioned label.
    """
    lower = str(text).lower()
    best = None  # (position, -len(label), label)
    for label in sorted({o.label for o in objects}):
        pos = _mention(lower, label)
        if pos is not None and (best is None or (pos, -len(label)) < best[:2]):
            best = (pos, -len(label), label)
    if best is None:
        return None
    candidates = [o for o in objects if o.label == best[2]]
    if point is None or len(candidates) == 1:
        return int(candidates[0].instance_id)
    centers = np.array([[(o.bbox_min[0] + o.bbox_max[0]) / 2, (o.bbox_min[2] + o.bbox_max[2]) / 2] for o in candidates])
    d = np.linalg.norm(centers - np.asarray(point, np.float64)[[0, 2]], axis=1)
    return int(candidates[int(np.argmin(d))].instance_id)
