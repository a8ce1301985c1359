"""Run logs: WORKDIR/metrics.jsonl, environment.json, TensorBoard events and PNG plots of the curves.

metrics.jsonl holds one JSON object per logged step ({"step": s, "loss": ..., other metrics}),
flushed as written. On resume from step N, records with step > N (written after the checkpoint by
the run that was killed) are dropped by an atomic rewrite, so the file reads as one uninterrupted run.
Only process 0 writes.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import platform
from typing import Any, Mapping

import jax

from scemos_jax.io_utils import atomic_path, atomic_write_text
from scemos_jax.provenance import git_commit

METRICS_FILENAME = "metrics.jsonl"
ENVIRONMENT_FILENAME = "environment.json"


def read_metrics(workdir: str | os.PathLike) -> list[dict]:
    """Every complete record of WORKDIR/metrics.jsonl (a torn last line from a kill is skipped)."""
    path = pathlib.Path(workdir) / METRICS_FILENAME
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def truncate_metrics(workdir: str | os.PathLike, last_step: int) -> int:
    """Keep only records with step <= last_step (atomic rewrite); returns how many were dropped."""
    path = pathlib.Path(workdir) / METRICS_FILENAME
    if not path.exists():
        return 0
    records = read_metrics(workdir)
    kept = [r for r in records if int(r.get("step", 0)) <= last_step]
    raw_lines = len(path.read_text().splitlines())
    if len(kept) != raw_lines:
        atomic_write_text(path, "".join(json.dumps(r, sort_keys=True) + "\n" for r in kept))
    return raw_lines - len(kept)


def environment_info(mesh) -> dict[str, Any]:
    return {
        "jax_version": jax.__version__,
        "backend": jax.default_backend(),
        "device_count": jax.device_count(),
        "local_device_count": jax.local_device_count(),
        "process_count": jax.process_count(),
        "mesh_shape": dict(mesh.shape),
        "devices": [str(d) for d in jax.devices()],
        "python": platform.python_version(),
        "platform": platform.platform(),
        "mitsuba_variant": _mitsuba_variant(),
        "commit": git_commit(),  # of the process that wrote it (a resumed run: the resuming one)
    }


def _mitsuba_variant() -> str:
    """The variant BEVs render with on this machine (probed once, cached); renders agree across variants."""
    from scemos_jax.errors import ScemosError
    from scemos_jax.scene.mitsuba_variant import select_variant

    try:
        return select_variant(None)
    except ScemosError as exc:
        return f"none ({exc})"


class MetricsLogger:
    """Appends records to metrics.jsonl and TensorBoard; process 0 only."""

    def __init__(self, workdir: str | os.PathLike, resume_step: int, enabled: bool | None = None):
        self.workdir = pathlib.Path(workdir)
        self.enabled = jax.process_index() == 0 if enabled is None else enabled
        self._file = None
        self._tb = None
        if not self.enabled:
            return
        self.workdir.mkdir(parents=True, exist_ok=True)
        truncate_metrics(self.workdir, resume_step)
        self._file = open(self.workdir / METRICS_FILENAME, "a")
        from tensorboardX import SummaryWriter
        # purge_step hides events after the checkpoint, as metrics.jsonl does.
        self._tb = SummaryWriter(str(self.workdir / "events"), purge_step=resume_step + 1)

    def write_environment(self, mesh) -> None:
        if self.enabled:
            atomic_write_text(self.workdir / ENVIRONMENT_FILENAME,
                              json.dumps(environment_info(mesh), indent=2, sort_keys=True) + "\n")

    def log(self, step: int, metrics: Mapping[str, Any]) -> dict:
        record = {"step": int(step)}
        record.update({k: float(v) for k, v in metrics.items()})
        if not self.enabled:
            return record
        # json cannot write NaN portably; a diverged value is logged as a string.
        safe = {k: (v if not isinstance(v, float) or math.isfinite(v) else str(v)) for k, v in record.items()}
        self._file.write(json.dumps(safe, sort_keys=True) + "\n")
        self._file.flush()
        for k, v in record.items():
            if k != "step" and math.isfinite(v):
                tag = f"val/{k[len('val_'):]}" if k.startswith("val_") else f"train/{k}"
                self._tb.add_scalar(tag, v, int(step))
        return record

    def flush(self) -> None:
        if self._tb is not None:
            self._tb.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
        if self._tb is not None:
            self._tb.close()
            self._tb = None


def plot_metrics(workdir: str | os.PathLike) -> list[pathlib.Path]:
    """One PNG per metric in WORKDIR/plots/, from metrics.jsonl (atomic writes)."""
    if jax.process_index() != 0:
        return []
    records = read_metrics(workdir)
    if not records:
        return []
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = pathlib.Path(workdir) / "plots"
    out_dir.mkdir(parents=True, exist_ok=True)
    keys = sorted({k for r in records for k in r if k != "step"})
    written = []
    for key in keys:
        pts = [(r["step"], r[key]) for r in records if isinstance(r.get(key), (int, float))]
        if not pts:
            continue
        fig, ax = plt.subplots(figsize=(6, 3.5), dpi=100)
        ax.plot([p[0] for p in pts], [p[1] for p in pts], lw=1)
        ax.set_xlabel("step")
        ax.set_ylabel(key)
        if key.startswith("loss") and all(p[1] > 0 for p in pts):
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.set_title(f"{pathlib.Path(workdir).name}: {key}")
        fig.tight_layout()
        path = out_dir / f"{key.replace('/', '_')}.png"
        try:
            with atomic_path(path) as tmp:
                fig.savefig(tmp)
        finally:
            plt.close(fig)
        written.append(path)
    return written
