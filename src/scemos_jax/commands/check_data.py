"""`scemos check-data DIR`: validate a dataset; print a summary (exit 0) or every problem (exit 1)."""

from __future__ import annotations

import sys

from scemos_jax.dataset.reader import open_dataset
from scemos_jax.dataset.validate import summarize_dataset, validate_dataset

NAME = "check-data"
HELP = "validate a dataset folder: exit 0 with a summary, or list every problem and exit 1"

# At most this many problems are printed in full; the rest are counted.
_MAX_SHOWN = 200


def add_arguments(parser) -> None:
    parser.add_argument("data", metavar="DIR", help="dataset folder (docs/dataset_format.md)")
    parser.add_argument("--all", action="store_true", help="print every problem, not the first 200")


def format_summary(summary: dict, root: str) -> str:
    """A one-screen text summary of `summarize_dataset`'s output."""
    lines = [f"{root}: OK  (name {summary['name']!r}, source {summary['source']!r})", ""]
    lines.append(f"  {'split':<7} {'scenes':>7} {'sequences':>10} {'frames':>11} {'hours':>8}")
    tot = {"scenes": 0, "sequences": 0, "frames": 0, "hours": 0.0}
    for split, row in summary["splits"].items():
        lines.append(f"  {split:<7} {row['scenes']:>7} {row['sequences']:>10} {row['frames']:>11} {row['hours']:>8.3f}")
        for k in tot:
            tot[k] += row[k]
    lines.append(f"  {'total':<7} {tot['scenes']:>7} {tot['sequences']:>10} {tot['frames']:>11} {tot['hours']:>8.3f}")
    lines.append("")
    fps = ", ".join(f"{k:g} fps x{v}" for k, v in summary["fps"].items())
    lines.append(f"  capture rates: {fps or 'none'};  extras: {', '.join(summary['extras']) or 'none'}")
    lines.append("")
    lines.append(f"  {'action':<11} {'count':>7} {'minutes':>8}")
    actions = summary["actions"]
    top = max((a["count"] for a in actions.values()), default=1)
    for name, a in actions.items():
        bar = "#" * max(1, round(30 * a["count"] / top))
        lines.append(f"  {name:<11} {a['count']:>7} {a['seconds'] / 60:>8.1f}  {bar}")
    if not actions:
        lines.append("  (no annotations)")
    return "\n".join(lines)


def run(args) -> int:
    problems = validate_dataset(args.data, progress=sys.stderr.isatty())
    if problems:
        shown = problems if args.all else problems[:_MAX_SHOWN]
        for p in shown:
            print(str(p))
        if len(shown) < len(problems):
            print(f"... and {len(problems) - len(shown)} more (use --all)")
        print(f"scemos check-data: {len(problems)} problem{'s' if len(problems) != 1 else ''} in {args.data}",
              file=sys.stderr)
        return 1
    ds = open_dataset(args.data)
    print(format_summary(summarize_dataset(ds), ds.root))
    return 0
