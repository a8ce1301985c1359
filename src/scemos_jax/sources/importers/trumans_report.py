"""The TRUMANS import report: every decision the importer takes on partial data, counted by segment.

Decisions (docs/trumans.md, "Partial data"): `actions_clipped`, `actions_dropped`,
`object_pose_short`, `object_pose_nan`, `object_mesh_missing`, `object_mat_invalid`, and for
augmented clips `augment_skipped` with its reason. Release-level notes (e.g. only one of
object_flag/object_mat) are lines of their own. The report is stored in `dataset.json` as
`info.import_report` and summarised on stderr.
"""

from __future__ import annotations

import collections


class ImportReport:
    def __init__(self):
        self.by_segment: dict[str, dict] = collections.defaultdict(dict)
        self.notes: list[str] = []
        self.facts: dict = {}          # named results of the checks (augmented clips, frame_id, fit, split)

    def count(self, segment: str, decisions: dict) -> None:
        """Add {decision: count} for `segment` (zero counts are ignored)."""
        for k, v in decisions.items():
            if v:
                self.by_segment[segment][k] = self.by_segment[segment].get(k, 0) + int(v)

    def totals(self) -> dict:
        out: dict = {}
        for decisions in self.by_segment.values():
            for k, v in decisions.items():
                out[k] = out.get(k, 0) + v
        return dict(sorted(out.items()))

    def to_json(self) -> dict:
        return {"decisions": self.totals(), "by_segment": {s: dict(sorted(d.items())) for s, d in sorted(self.by_segment.items())},
                "notes": list(self.notes), **self.facts}

    def lines(self) -> list[str]:
        """Short human-readable lines: the checks' results, notes, then one line per decision with a few segments."""
        f = self.facts
        out = []
        if "scenes" in f:
            s, sp = f["scenes"], f["split"]["rooms"]
            out.append(f"rooms: {s['referenced']} of the {s['listed']} in scene_list.npy are used by frames; split "
                       f"'{f['split']['rule']}': {sp['train']} train, {sp['val']} val, {sp['test']} test")
        if "augmented" in f:
            a = f["augmented"]
            skipped = "; ".join(f"{v['clips']} skipped: {why}" for why, v in a["skipped"].items())
            out.append(f"augmented clips: {a['clips']} ({a['frames']} frames), {a['imported']} imported"
                       + (f"; {skipped}" if skipped else ""))
        if f.get("frame_id", {}).get("irregular_segments"):
            fi = f["frame_id"]
            out.append(f"frame_id: {fi['irregular_segments']} segments are not 0..n-1 (e.g. {fi['examples'][0]}); "
                       f"segment-local frames counted by {fi['index']}")
        if f.get("smplx_fit"):
            fit = f["smplx_fit"]
            body = f.get("body", {})
            out.append(f"SMPL-X ({body.get('gender')}, betas {body.get('betas')}) vs human_joints[:, :22] over "
                       f"{fit['frames']} frames: mean {fit['mean_m'] * 1e3:.3f} mm, "
                       f"max {fit['max_m'] * 1e3:.3f} mm ({'under' if fit['under_1mm'] else 'NOT under'} 1 mm)")
        out += self.notes
        for k, v in self.totals().items():
            segs = sorted(s for s, d in self.by_segment.items() if k in d)
            more = f" and {len(segs) - 3} more" if len(segs) > 3 else ""
            out.append(f"{k}: {v} in {len(segs)} segment{'s' if len(segs) != 1 else ''} ({', '.join(segs[:3])}{more})")
        return out
