"""Where a written file came from: the commit of the code that wrote it (reports, weight exports)."""

from __future__ import annotations

import pathlib
import subprocess


def git_commit() -> str | None:
    """HEAD of the git checkout this code runs from; None when there is none (an installed wheel)."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                             cwd=pathlib.Path(__file__).resolve().parent)
        return out.stdout.strip() or None if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None
