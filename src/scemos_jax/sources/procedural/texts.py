"""Instruction texts: several paraphrases per action, naming the target object by its instance
name ("dark blue armchair"); the rng picks one."""

from __future__ import annotations

import numpy as np

TEMPLATES = {
    "walk": ("walk to the {name}", "go over to the {name}", "walk towards the {name}",
             "head to the {name}", "make your way to the {name}"),
    "walk_free": ("walk across the room", "take a walk through the room", "walk over there",
                  "stroll to the other side of the room"),
    "walk_sit": ("walk to the {name} and sit down", "go to the {name} and take a seat",
                 "walk over to the {name} and sit on it", "head to the {name} and sit down"),
    "sit": ("sit down on the {name}", "take a seat on the {name}", "sit on the {name}",
            "have a seat on the {name}"),
    "stand_up": ("stand up from the {name}", "get up from the {name}", "rise from the {name}",
                 "stand up"),
    "walk_lie": ("walk to the {name} and lie down", "go to the {name} and lie down on it"),
    "lie": ("lie down on the {name}", "lie on the {name}", "sit on the {name} and lie down",
            "get into the {name} and lie on your back"),
    "get_up": ("get up from the {name}", "get out of the {name}", "sit up and get off the {name}"),
    "step_up": ("step up onto the {name}", "climb onto the {name}", "step onto the {name}",
                "get up on the {name}"),
    "step_down": ("step down from the {name}", "turn around and step off the {name}",
                  "get down from the {name}"),
    "turn": ("turn around", "turn to the {dir}", "turn {dir}"),
    "idle": ("stand still", "wait for a moment", "stand and wait", "pause for a few seconds"),
}


def instruction(rng: np.random.Generator, kind: str, name: str | None = None, direction: str = "left") -> str:
    """One paraphrase for `kind` (a TEMPLATES key) with the object `name` filled in."""
    options = TEMPLATES[kind]
    if name is None:
        options = tuple(o for o in options if "{name}" not in o) or options
    text = options[int(rng.integers(len(options)))]
    return text.format(name=name or "object", dir=direction)
