"""Render speed of the two BEV views at one size, in one process on one procedural room.

    .venv/bin/python benchmarks/bev_views.py --size 64 --spp 4 --renders 100

Rows: the corner view (Mitsuba, perspective, the selected variant); the overhead framing rendered
by Mitsuba (an orthographic sensor above the start, heading up, the same extent: the candidate the
Embree cast replaces); the overhead view cast with Embree (scene/overhead.py, what
encoders.bev_view = "overhead" uses). Every row renders the same random starts in the room, after
one warm-up render; setup (building the renderer) is timed apart. One JSON line on stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--spp", type=int, default=4)
    ap.add_argument("--renders", type=int, default=100)
    ap.add_argument("--extent", type=float, default=8.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    from scemos_jax.sources.procedural.room import make_room
    from scemos_jax.scene.bev import BevRenderer
    from scemos_jax.scene.overhead import OverheadRenderer

    room = make_room(np.random.default_rng(args.seed), "bench_room")
    rng = np.random.default_rng(args.seed + 1)
    starts = np.stack([room.random_free_spot(rng) for _ in range(args.renders)])
    yaws = rng.uniform(-np.pi, np.pi, args.renders)

    def timed(make, render):
        t0 = time.perf_counter()
        renderer = make()
        setup = time.perf_counter() - t0
        render(renderer, starts[0], yaws[0])  # warm-up (JIT variants compile here)
        t0 = time.perf_counter()
        for xz, yaw in zip(starts, yaws):
            render(renderer, xz, yaw)
        per = (time.perf_counter() - t0) / args.renders
        return {"setup_s": round(setup, 3), "s_per_render": round(per, 5), "renders_per_s": round(1.0 / per, 1)}

    def ortho(r, xz, yaw):
        import mitsuba as mi

        eye = [float(xz[0]), 10.0, float(xz[1])]
        up = [float(np.sin(yaw)), 0.0, float(np.cos(yaw))]  # the body's forward is the image's up
        half = args.extent / 2
        to_world = mi.ScalarTransform4f().look_at(origin=eye, target=[eye[0], 0.0, eye[2]], up=up) @ \
            mi.ScalarTransform4f().scale([half, half, 1.0])
        return r.render_through({"type": "orthographic", "to_world": to_world}, {})

    corner = lambda: BevRenderer(room, size=args.size, spp=args.spp)  # noqa: E731
    rows = {
        "corner_mitsuba": timed(corner, lambda r, xz, yaw: r.render(xz, yaw)),
        "overhead_mitsuba_orthographic": timed(corner, ortho),
        "overhead_embree": timed(lambda: OverheadRenderer(room, size=args.size, extent=args.extent, spp=args.spp),
                                 lambda r, xz, yaw: r.render(xz, yaw)),
    }
    variant = corner().variant
    print(json.dumps({"size": args.size, "spp": args.spp, "renders": args.renders, "extent": args.extent,
                      "mitsuba_variant": variant, "load_before": os.getloadavg()[0], "rows": rows}))


if __name__ == "__main__":
    main()
