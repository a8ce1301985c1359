"""Train/val/test split of TRUMANS rooms (docs/trumans.md, "Splits").

`scene_list.npy` names look like UUIDs, so no sort order recovers the paper's scene numbering, and
it may name rooms that no frame uses. Only the referenced rooms are ranked, in natural sort order:
  - "released" (default), the rule of the released SceMoS code: the first int(0.7 S) train, the
    rest test (at least one train room);
  - "70-10-20": the first round(0.7 S) train, the next round(0.1 S) val, the rest test.
"""

from __future__ import annotations

from scemos_jax.errors import DataError
from scemos_jax.sources.importers.trumans_layout import natural_key

SPLIT_RULES = {
    "released": "referenced rooms in natural sort order: first int(0.7 S) train, rest test",
    "70-10-20": "referenced rooms in natural sort order: first round(0.7 S) train, next round(0.1 S) val, rest test",
}


def split_of_rank(rank: int, count: int, rule: str = "released") -> str:
    """The split of the room at natural-sort `rank` (0-based) among `count` referenced rooms."""
    if rule == "released":
        return "train" if rank < max(1, int(0.7 * count)) else "test"
    if rule == "70-10-20":
        n_train = max(1, round(0.7 * count))
        n_val = round(0.1 * count)
        return "train" if rank < n_train else "val" if rank < n_train + n_val else "test"
    raise DataError(f"--split must be one of {', '.join(SPLIT_RULES)}, got {rule!r}")


def room_splits(referenced: list, rule: str = "released") -> dict:
    """{room name: split} for the referenced room names."""
    order = sorted(set(referenced), key=natural_key)
    return {room: split_of_rank(rank, len(order), rule) for rank, room in enumerate(order)}
