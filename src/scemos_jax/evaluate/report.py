"""Write the evaluation report: report.json (every number) and report.md (the tables: Table 1, the
strata with their 95 % intervals, the paired differences, the goal head's error, Table 2)."""

from __future__ import annotations

import json
import math
import pathlib

from scemos_jax.configs import atomic_write_text

TABLE1 = (("fid", "FID ↓"), ("diversity", "Div →"), ("pfc", "PFC ↓"), ("foot_skate", "Skate m/s ↓"),
          ("contact", "Contact ↑"), ("goal_reach", "Goal ↑"), ("on_target", "On target ↑"),
          ("penetration_mean_cm", "Pen. mean cm ↓"), ("penetration_max_cm", "Pen. max cm ↓"),
          ("collision_share", "Collision ↓"))
TEXT_MOTION = (("r_precision_top1", "R-prec. top-1 ↑"), ("r_precision_top2", "top-2 ↑"),
               ("r_precision_top3", "top-3 ↑"), ("mm_dist", "MM-Dist ↓"), ("multimodality", "MModality ↑"))
STRATA_COLUMNS = (("goal_reach", "Goal ↑"), ("on_target", "On target ↑"), ("contact", "Contact ↑"),
                  ("collision_share", "Collision ↓"), ("penetration_mean_cm", "Pen. mean cm ↓"))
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


def _interval(cell: dict) -> str:
    """"value [low, high]" of an interval cell (intervals.py), "–" when there is nothing to measure."""
    if cell.get("value") is None:
        return "–"
    if cell.get("low") is None:
        return _fmt(cell["value"])
    return f"{_fmt(cell['value'])} [{_fmt(cell['low'])}, {_fmt(cell['high'])}]"


def _strata(report: dict) -> list[str]:
    if not report.get("strata"):
        return []
    lines = ["## Scene use by stratum", "",
             "Navigation: start > 1 m from the target area; at target: within 1 m; in place: no target, "
             f"or stand_up / get_up / step_down. Sampled rows over {report['seeds'].get('paired', 1)} paired "
             "seed(s); value [95 % bootstrap interval, cases resampled]. Definitions: docs/metrics.md."]
    for name, stratum in report.get("strata", {}).items():
        lines += ["", f"### {name} ({stratum['cases']} cases)", "",
                  "| method | seeds | " + " | ".join(t for _, t in STRATA_COLUMNS) + " |",
                  "|---|---|" + "---|" * len(STRATA_COLUMNS)]
        for row, cells in stratum["rows"].items():
            lines.append(f"| {row} | {cells['seeds']} | " + " | ".join(_interval(cells[k]) for k, _ in STRATA_COLUMNS)
                         + " |")
    by_action = report.get("on_target_by_action") or {}
    if by_action:
        rows = list(next(iter(by_action.values()))["rows"])
        lines += ["", "### On target by action (navigation)", "",
                  "| method | " + " | ".join(f"{g} ({v['cases']})" for g, v in by_action.items()) + " |",
                  "|---|" + "---|" * len(by_action)]
        for row in rows:
            lines.append(f"| {row} | " + " | ".join(_interval(v["rows"][row]) for v in by_action.values()) + " |")
    for pair, by_stratum in report.get("paired", {}).items():
        lines += ["", f"### Paired difference: {pair}", "",
                  "| stratum | " + " | ".join(f"Δ {t[:-2]}" for _, t in STRATA_COLUMNS) + " |",
                  "|---|" + "---|" * len(STRATA_COLUMNS)]
        for name, cells in by_stratum.items():
            lines.append(f"| {name} | " + " | ".join(_interval(cells[k]) for k, _ in STRATA_COLUMNS) + " |")
    return lines + [""]


def _goal_head(report: dict) -> list[str]:
    if not report.get("goal_head"):
        return []
    lines = ["## Goal head at the first capture", "",
             "Metres between the goal head's world estimate (from the case's first BEV and text, before any "
             "token) and the true end of the annotation, against chance (the train split's mean goal placed at "
             "the start); value [95 % bootstrap interval].", "",
             "| stratum | cases | head m ↓ | chance m | head − chance m ↓ |", "|---|---|---|---|---|"]
    for name, cell in report["goal_head"].items():
        cells = [_interval(cell.get(k, {})) for k in ("head_m", "chance_m", "head_minus_chance_m")]
        lines.append(f"| {name} | {cell['head_m'].get('cases', 0)} | " + " | ".join(cells) + " |")
    return lines + [""]


def markdown(report: dict) -> str:
    enc = report["encoders"]
    lines = ["# Evaluation report", "",
             f"Dataset `{report['dataset']['name']}` ({report['dataset']['source']}, identity "
             f"`{report['dataset']['identity']}`), test split, {report['manifest']['num_cases']} cases "
             f"(manifest v{report['manifest']['version']}, `{report['manifest']['hash'][:12]}`), "
             f"{report['fps']:g} fps. Commit `{report.get('commit') or 'unknown'}`.", "",
             f"Encoders: text `{enc['text']['name']}` (pretrained: {enc['text']['pretrained']}), "
             f"BEV `{enc['bev']['name']}` (pretrained: {enc['bev']['pretrained']}).", ""]
    read = report.get("checkpoints")
    if read:
        lines += [f"Checkpoints ({read['which']}): " + ", ".join(f"{k} `{v}`" for k, v in read.items() if k != "which")
                  + ".", ""]
    lines += ["## Table 1: generation on the test split", ""]
    lines += _table(report["table1"], TABLE1)
    lines += ["", "The ground-truth row's FID is between its two halves (even / odd cases): the sampling noise "
              "floor. Sampled rows: the first seed. Definitions: docs/metrics.md.", ""]
    if any("r_precision_top1" in row for row in report["table1"].values()):
        lines += ["## Text-to-motion metrics (as in the text-to-motion literature)", ""]
        lines += _table({k: v for k, v in report["table1"].items() if "r_precision_top1" in v}, TEXT_MOTION)
        lines += ["", "R-precision in pools of 32 cases (each case's first instruction); MultiModality over the "
                  "paired seeds of a case ('–' with one seed).", ""]
    lines += _strata(report)
    lines += _goal_head(report)
    lines += ["## Table 2: tokenizer reconstruction (test split)", ""]
    lines += _table(report["table2"], TABLE2)
    if report.get("notes"):
        lines += ["", "## Notes", ""] + [f"- {n}" for n in report["notes"]]
    return "\n".join(lines) + "\n"


def write_report(report: dict, path: pathlib.Path) -> None:
    """report.json at `path` and report.md beside it, both atomically."""
    path = pathlib.Path(path)
    atomic_write_text(path, json.dumps(report, indent=2, sort_keys=True, allow_nan=False) + "\n")
    atomic_write_text(path.with_suffix(".md"), markdown(report))
