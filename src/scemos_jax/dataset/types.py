"""Plain data types of the dataset API (docs/dataset_format.md).

Shared by the writer, the reader and the generators.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Optional

import numpy as np

# Actions that annotations name. Importers map their own vocabulary onto these.
ACTIONS = ("walk", "turn", "sit", "stand_up", "lie", "get_up", "step_up", "step_down", "idle")

# Split names a dataset may use (splits are by scene).
SPLITS = ("train", "val", "test")

# The on-disk format marker and the newest version this code reads and writes (docs/dataset_format.md).
FORMAT_NAME = "scemos-dataset"
FORMAT_VERSION = 1

# The shortest sequence, in capture frames: motion features describe a frame and the step to the next.
MIN_SEQUENCE_FRAMES = 2


@dataclasses.dataclass(frozen=True)
class Annotation:
    """A text instruction over frames [start, end) of its sequence, at the sequence's capture rate."""

    start: int
    end: int
    text: str
    action: str
    target: Optional[int] = None  # instance id of the target object, or None

    def to_json(self) -> dict[str, Any]:
        return {"start": int(self.start), "end": int(self.end), "text": str(self.text),
                "action": str(self.action), "target": None if self.target is None else int(self.target)}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "Annotation":
        target = d.get("target")
        return cls(start=int(d["start"]), end=int(d["end"]), text=str(d["text"]),
                   action=str(d["action"]), target=None if target is None else int(target))


@dataclasses.dataclass(frozen=True)
class SceneObject:
    """One object instance in a scene.

    affordances: a dict with any of the keys
      "seat": {"height": m, "center": [x, z], "size": [w, d], "yaw": rad (facing of a seated person)}
      "lie":  {"height": m, "center": [x, z], "size": [w, d], "yaw": rad (head direction)}
      "step": {"height": m, "center": [x, z], "size": [w, d], "yaw": rad}
    """

    instance_id: int
    label: str                  # category: "sofa", "armchair", "bed", "table", ...
    name: str                   # words that name this instance: "dark blue armchair"
    color: tuple                # RGB in [0, 1]
    bbox_min: tuple             # (x, y, z) metres
    bbox_max: tuple
    affordances: dict = dataclasses.field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["color"] = [float(c) for c in self.color]
        d["bbox_min"] = [float(c) for c in self.bbox_min]
        d["bbox_max"] = [float(c) for c in self.bbox_max]
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "SceneObject":
        return cls(
            instance_id=int(d["instance_id"]),
            label=str(d["label"]),
            name=str(d.get("name", d["label"])),
            color=tuple(float(c) for c in d["color"]),
            bbox_min=tuple(float(c) for c in d["bbox_min"]),
            bbox_max=tuple(float(c) for c in d["bbox_max"]),
            affordances=dict(d.get("affordances", {})),
        )


@dataclasses.dataclass
class SceneMesh:
    """A scene's triangles with the instance id of each face (-1: room structure such as floor and walls)."""

    vertices: np.ndarray        # (V, 3) float32, metres, y up
    faces: np.ndarray           # (F, 3) int32
    face_instance: np.ndarray   # (F,) int32
