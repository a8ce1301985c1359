"""Stage markers: W/stages/<stage>.json, written atomically when a stage finishes.

A marker holds the hash of everything the stage depended on (its config block and the hashes of
the stages before it). A stage is done when its marker exists with the current hash; any change
upstream changes the hash and the stage runs again.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

from scemos_jax.configs import atomic_write_text
from scemos_jax.errors import DataError
from scemos_jax.workdir import marker_path


def stage_hash(*parts: Any) -> str:
    """SHA-256 (16 hex) of the canonical JSON of `parts` (config dicts, upstream hashes, strings)."""
    text = json.dumps(parts, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def read_marker(workdir, stage: str) -> dict | None:
    path = marker_path(workdir, stage)
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise DataError(f"{path}: stage marker is not valid JSON ({exc}); delete it to rerun the stage") from exc


def is_done(workdir, stage: str, digest: str) -> bool:
    marker = read_marker(workdir, stage)
    return marker is not None and marker.get("hash") == digest


def write_marker(workdir, stage: str, digest: str, seconds: float, outputs: dict) -> None:
    record = {"stage": stage, "hash": digest, "seconds": round(float(seconds), 3), "outputs": outputs}
    atomic_write_text(marker_path(workdir, stage), json.dumps(record, indent=2, sort_keys=True) + "\n")
