"""Where navigation motions go, and what their colliding frames are in, on the validation rooms.

    .venv/bin/python benchmarks/navigation_paths.py --workdir W --data DATA --settings steer=0 steer=5

For each setting (keys of the pipeline config's `generate` block, as benchmarks/generation_sweep.py)
and each goal source (the goal head; `--oracle`: the annotation's true end), over the navigation
cases of the validation split and --seeds paired seeds, one JSON line with:
- `bearing_error_deg_median`: the angle between where the motion ended up (last pelvis minus
  first) and where the annotation ends, seen from the start; `distance_ratio_median`: how far it
  went along that line, over the distance to the annotation's end;
- `ever_within_0_5m`: the share of motions whose pelvis ever came within 0.5 m of the target area;
  `near_at_end`: within it at the last frame;
- `colliding_frames`: the share of colliding frames (metrics.colliding_frames) and `in`: what the
  deepest capsule point of each colliding frame is in: the target object, another object (inside
  its bounding box, 5 cm margin), the floor (a point within 0.2 m of the floor more than 5 cm
  deep), the pelvis outside the room, else a wall.
"""

from __future__ import annotations

import argparse
import collections
import json
import pathlib
import sys

import numpy as np

from scemos_jax.body import capsules
from scemos_jax.evaluate import metrics
from scemos_jax.evaluate.interaction import rectangle_distance
from scemos_jax.evaluate.runner import SceneCache, generate_cases, seeded

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from generation_sweep import add_arguments, generate_block, validation_navigation  # noqa: E402


def _signed_angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(a[0] * b[1] - a[1] * b[0], a @ b)))


def collision_place(joints: np.ndarray, t: int, sdf, scene, target: int) -> str:
    """What frame t's deepest capsule point is in (module docstring)."""
    if sdf.outside(joints[t:t + 1, 0][:, [0, 2]])[0]:
        return "pelvis outside the room"
    points, radii = capsules.capsule_points(joints[t])
    depth = np.asarray(sdf(points), np.float64) - radii
    i = int(np.argmin(depth))
    q = points[i]
    if q[1] < 0.2 and depth[i] < -metrics.COLLISION_DEPTH:
        return "floor"
    inside = [o.instance_id for o in scene.objects
              if all(o.bbox_min[k] - 0.05 <= q[k] <= o.bbox_max[k] + 0.05 for k in range(3))]
    if not inside:
        return "wall"
    return "target object" if target in inside else "other object"


def path_figures(motions: list, cases: list, ends: list, scenes: SceneCache, ds) -> dict:
    angles, ratios, ever, near, places = [], [], [], [], collections.Counter()
    frames = colliding = 0
    for m, c, end in zip(motions, cases, ends):
        spec = scenes.inputs(c)["goal"]
        pelvis = m[:, 0, [0, 2]]
        d = np.array([rectangle_distance(p, spec["center"], spec["size"], spec["yaw"]) for p in pelvis])
        went, wanted = pelvis[-1] - pelvis[0], np.asarray(end) - pelvis[0]
        angles.append(abs(_signed_angle(wanted, went)))
        ratios.append(float(np.linalg.norm(went) / max(np.linalg.norm(wanted), 1e-6)))
        ever.append(bool(d.min() <= 0.5))
        near.append(bool(d[-1] <= 0.5))
        sdf, scene = scenes.sdf(c["scene"]), ds.scene(c["scene"])
        flags = metrics.colliding_frames(m, sdf)
        frames += len(m)
        colliding += int(flags.sum())
        for t in np.flatnonzero(flags):
            places[collision_place(m, int(t), sdf, scene, int(c["target"]))] += 1
    return {"motions": len(motions), "bearing_error_deg_median": round(float(np.median(angles)), 1),
            "distance_ratio_median": round(float(np.median(ratios)), 3),
            "ever_within_0_5m": round(float(np.mean(ever)), 3), "near_at_end": round(float(np.mean(near)), 3),
            "colliding_frames": round(colliding / max(frames, 1), 3),
            "in": {k: round(v / max(colliding, 1), 3) for k, v in places.most_common()}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(ap, "steer=0")
    ap.add_argument("--oracle", action="store_true", help="also with the oracle goal")
    args = ap.parse_args(argv)

    config, nav, ds, scenes, models, ends = validation_navigation(args)
    for text in args.settings:
        gen = generate_block(config, text)
        for kind in ("head",) + (("oracle",) if args.oracle else ()):
            motions, cases = [], []
            for k in range(args.seeds):
                run = seeded(nav, k)
                motions += generate_cases(models, ds, run, gen, progress=False, goals=ends if kind == "oracle" else None)
                cases += run
            record = {"setting": text, "goal": kind, "cases": len(nav), "seeds": args.seeds,
                      **path_figures(motions, cases, ends * args.seeds, scenes, ds)}
            print(json.dumps(record), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
