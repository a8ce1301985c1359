"""Colours of the synthetic world: one hue per category, one named shade per instance.

The BEV camera sees semantics through colour, and the instructions name objects by colour
("the dark blue armchair"), so every (shade, hue, category) name is unique within a room.
"""

from __future__ import annotations

import colorsys

import numpy as np

# category -> (hue word, hue in [0, 1), saturation at the plain shade)
CATEGORY_HUES: dict[str, tuple[str, float, float]] = {
    "sofa": ("blue", 0.61, 0.70),
    "armchair": ("green", 0.33, 0.65),
    "chair": ("orange", 0.08, 0.85),
    "bed": ("purple", 0.77, 0.55),
    "table": ("red", 0.00, 0.75),
    "stool": ("yellow", 0.15, 0.85),
    "cabinet": ("teal", 0.49, 0.70),
    "shelf": ("brown", 0.07, 0.55),
    "platform": ("pink", 0.90, 0.45),
}

# shade word -> HSV value multiplier and saturation multiplier; at most three instances per category.
SHADES: dict[str, tuple[float, float]] = {"dark": (0.45, 1.0), "": (0.75, 1.0), "light": (0.95, 0.5)}
MAX_INSTANCES_PER_CATEGORY = len(SHADES)

FLOOR_COLOR = (0.62, 0.62, 0.62)   # neutral grey
WALL_COLOR = (0.82, 0.82, 0.82)    # lighter neutral grey


def shade_rgb(category: str, shade: str) -> tuple[float, float, float]:
    """RGB in [0, 1] of `shade` ("dark", "", "light") of the category's hue."""
    _, hue, sat = CATEGORY_HUES[category]
    v_mul, s_mul = SHADES[shade]
    r, g, b = colorsys.hsv_to_rgb(hue, sat * s_mul, v_mul)
    return (round(r, 4), round(g, 4), round(b, 4))


def instance_name(category: str, shade: str) -> str:
    """Words naming one instance: "dark blue sofa", "green armchair", "light pink platform"."""
    hue_word = CATEGORY_HUES[category][0]
    return " ".join(w for w in (shade, hue_word, category) if w)


def assign_shades(rng: np.random.Generator, categories: list[str]) -> list[str]:
    """A distinct shade for every instance of the same category, in the order given.

    Raises ValueError when a category has more instances than there are shades.
    """
    by_cat: dict[str, list[str]] = {}
    out = []
    for cat in categories:
        if cat not in by_cat:
            by_cat[cat] = list(rng.permutation(list(SHADES)))
        if not by_cat[cat]:
            raise ValueError(f"more than {MAX_INSTANCES_PER_CATEGORY} instances of {cat!r} in one room")
        out.append(str(by_cat[cat].pop()))
    return out
