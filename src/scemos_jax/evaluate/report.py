"""Write the evaluation report: report.json (every number) and report.md (the two tables)."""

from __future__ import annotations

import json
import math
import pathlib

from scemos_jax.configs import atomic_write_text

TABLE1 = (("fid", "FID ↓"), ("diversity", "Div →"), ("pfc", "PFC ↓"), ("foot_skate", "Skate m/s ↓"),
          ("contact", "Contact ↑"), ("goal_reach", "Goal ↑"), ("penetration_mean_cm", "Pen. mean cm ↓"),
          ("penetration_max_cm", "Pen. max cm ↓"))
TABLE2 = (("mpjpe_mm", "MPJPE mm ↓"), ("mpjve_mm", "MPJVE mm ↓"), ("penetration_mean_cm", "Pen. mean cm ↓"),
          ("penetration_max_cm", "Pen. max cm ↓"), ("mpjpe_local_mm", "pelvis-rel. MPJPE mm ↓"),
          ("root_drift_mm", "root drift mm ↓"))


def _fmt(value) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{value:.3g}" if abs(value) < 1000 else f"{value:.0f}"


def _table(rows: dict, columns) -> list[str]:
    lines = ["| method | " + " | ".join(title for _, title in columns) + " |",
             "|---|" + "---|" * len(columns)]
    for name, row in rows.items():
        lines.append(f"| {name} | " + " | ".join(_fmt(row.get(key)) for key, _ in columns) + " |")
    return lines


def markdown(report: dict) -> str:
    enc = report["encoders"]
    lines = ["# Evaluation report", "",
             f"Dataset `{report['dataset']['name']}` ({report['dataset']['source']}, identity "
             f"`{report['dataset']['identity']}`), test split, {report['manifest']['num_cases']} cases "
             f"(manifest v{report['manifest']['version']}, `{report['manifest']['hash'][:12]}`), "
             f"{report['fps']:g} fps. Commit `{report.get('commit') or 'unknown'}`.", "",
             f"Encoders: text `{enc['text']['name']}` (pretrained: {enc['text']['pretrained']}), "
             f"BEV `{enc['bev']['name']}` (pretrained: {enc['bev']['pretrained']}).", "",
             "## Table 1: generation on the test split", ""]
    lines += _table(report["table1"], TABLE1)
    lines += ["", "The ground-truth row's FID is between its two halves (even / odd cases): the sampling noise "
              "floor. Definitions: docs/metrics.md.", "", "## Table 2: tokenizer reconstruction (test split)", ""]
    lines += _table(report["table2"], TABLE2)
    if report.get("notes"):
        lines += ["", "## Notes", ""] + [f"- {n}" for n in report["notes"]]
    return "\n".join(lines) + "\n"


def write_report(report: dict, path: pathlib.Path) -> None:
    """report.json at `path` and report.md beside it, both atomically."""
    path = pathlib.Path(path)
    atomic_write_text(path, json.dumps(report, indent=2, sort_keys=True, allow_nan=False) + "\n")
    atomic_write_text(path.with_suffix(".md"), markdown(report))
