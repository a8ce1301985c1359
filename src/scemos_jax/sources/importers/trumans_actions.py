"""`Actions/<segment>.txt`: tab-separated `start<TAB>end<TAB>text` lines in segment-local frames.

Both ends are inclusive (the release's own tools take frames start…end), so a line covers the
half-open range [start, end + 1). Empty lines are skipped. A line that runs past its segment is
clipped to it (or dropped when it starts past the end) and counted; a line that cannot be read is a
problem naming the file and line.
"""

from __future__ import annotations

import os

from scemos_jax.sources.importers.trumans_layout import Piece


def read_actions(path: str, num_local_frames: int) -> tuple[list[tuple[int, int, str]], list[str], dict]:
    """([(start, stop, text)] half-open segment-local ranges, [problems], decisions) of one actions file.

    decisions counts `actions_clipped` (end past the segment's frames) and `actions_dropped`
    (start past them) lines.
    """
    spans, problems = [], []
    decisions = {"actions_clipped": 0, "actions_dropped": 0}
    with open(path, encoding="utf-8", errors="replace") as f:
        for line_no, line in enumerate(f, 1):
            line = line.rstrip("\r\n")
            if not line.strip():
                continue
            fields = line.split("\t")
            if len(fields) < 3:
                problems.append(f"{path}:{line_no}: expected 'start<TAB>end<TAB>text', got {line[:60]!r}")
                continue
            try:
                start, end = int(fields[0]), int(fields[1])
            except ValueError:
                problems.append(f"{path}:{line_no}: start and end must be integers, got {fields[0]!r} {fields[1]!r}")
                continue
            text = "\t".join(fields[2:]).strip()
            if not text:
                problems.append(f"{path}:{line_no}: empty text")
            elif not 0 <= start <= end:
                problems.append(f"{path}:{line_no}: frames {start}..{end} are not an increasing range")
            elif start >= num_local_frames:
                decisions["actions_dropped"] += 1
            else:
                decisions["actions_clipped"] += end >= num_local_frames
                spans.append((start, min(end + 1, num_local_frames), text))
    return spans, problems, {k: v for k, v in decisions.items() if v}


def spans_on_piece(spans: list[tuple[int, int, str]], piece: Piece) -> list[tuple[int, int, str]]:
    """The spans that overlap `piece`, clipped to it and counted from its first frame."""
    lo, hi = piece.local_start, piece.local_start + (piece.stop - piece.start)
    out = []
    for start, stop, text in spans:
        a, b = max(start, lo), min(stop, hi)
        if a < b:
            out.append((a - lo, b - lo, text))
    return out


def actions_path(root: str, segment: str) -> str:
    return os.path.join(root, "Actions", f"{segment}.txt")
