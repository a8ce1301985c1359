"""`scemos bench sensing`: height-map rays/s and maps/s against bare embreex on the same rays, and BEV
renders/s per working Mitsuba variant. Encoder throughput comes from `bench/encoders.py` when present."""

from __future__ import annotations

import importlib
import time

import numpy as np
import trimesh
from tqdm import tqdm

HELP = "height-map and BEV throughput (plus encoder throughput when bench/encoders.py exists)"


def bench_room() -> trimesh.Trimesh:
    """A 6 m × 5 m room with walls, a ceiling and boxes of furniture (about 100 triangles), coloured."""
    def box(c, s, rgb):
        b = trimesh.creation.box(s, transform=trimesh.transformations.translation_matrix(c))
        b.visual.face_colors = (np.array(list(rgb) + [1.0]) * 255).astype(np.uint8)
        return b

    grey = (0.8, 0.8, 0.78)
    parts = [box((0, -0.05, 0), (6, 0.1, 5), grey), box((-3.05, 1.25, 0), (0.1, 2.5, 5), grey),
             box((3.05, 1.25, 0), (0.1, 2.5, 5), grey), box((0, 1.25, -2.55), (6.2, 2.5, 0.1), grey),
             box((0, 1.25, 2.55), (6.2, 2.5, 0.1), grey), box((0, 2.55, 0), (6.2, 0.1, 5.2), grey),
             box((-2, 0.22, -1.8), (1.8, 0.44, 0.8), (0.2, 0.35, 0.7)), box((2, 0.37, 1.2), (1, 0.75, 0.6), (0.5, 0.33, 0.18)),
             box((1.8, 0.25, -1.5), (1.2, 0.5, 2.0), (0.25, 0.6, 0.35))]
    return trimesh.util.concatenate(parts)


def _best(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def heightmap_records(mesh, repeats: int, n_maps: int = 2048, grid: int = 32) -> list[dict]:
    from embreex import mesh_construction, rtcore_scene

    from scemos_jax.scene.heightmap import HeightMapSampler

    rng = np.random.default_rng(0)
    xz, yaw = rng.uniform(-2.5, 2.5, (n_maps, 2)), rng.uniform(-np.pi, np.pi, n_maps)
    sampler2 = HeightMapSampler(mesh, grid=grid)
    sampler1 = HeightMapSampler(mesh, grid=grid, threads=1)
    origins = sampler1.ray_origins(xz, yaw)
    dirs = np.zeros_like(origins)
    dirs[:, 1] = -1.0
    bare = rtcore_scene.EmbreeScene()
    _keep = mesh_construction.TriangleMesh(bare, np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.int32))
    rays = len(origins)
    t_bare = _best(lambda: bare.run(origins, dirs, output=1), repeats)
    t1 = _best(lambda: sampler1.sample(xz, yaw), repeats)
    t2 = _best(lambda: sampler2.sample(xz, yaw), repeats)
    del _keep
    common = {"bench": "sensing", "what": "heightmap", "grid": grid, "maps": n_maps, "rays": rays}
    return [
        {**common, "impl": "bare_embreex_1thread", "rays_per_s": rays / t_bare, "maps_per_s": n_maps / t_bare},
        {**common, "impl": "HeightMapSampler_1thread", "rays_per_s": rays / t1, "maps_per_s": n_maps / t1,
         "ratio_to_bare": t_bare / t1},
        {**common, "impl": f"HeightMapSampler_{sampler2.caster.threads}threads", "rays_per_s": rays / t2,
         "maps_per_s": n_maps / t2, "ratio_to_bare": t_bare / t2},
    ]


def bev_records(mesh, repeats: int, size: int = 224, spp: int = 4) -> list[dict]:
    from scemos_jax.scene.bev import BevRenderer
    from scemos_jax.scene.mitsuba_variant import working_variants

    out = []
    for variant in tqdm(working_variants(), desc="bench BEV variants", leave=False):
        renderer = BevRenderer(mesh, size=size, spp=spp, variant=variant)
        t = _best(lambda: renderer.render((0.5, 0.3), 0.7), repeats)
        out.append({"bench": "sensing", "what": "bev", "variant": variant, "size": size, "spp": spp,
                    "renders_per_s": 1.0 / t, "seconds_per_render": t})
    return out


def encoder_records(args) -> list[dict]:
    try:
        module = importlib.import_module("scemos_jax.bench.encoders")
    except ImportError:
        return [{"bench": "sensing", "what": "encoders", "skipped": "scemos_jax.bench.encoders is not there"}]
    return list(module.run(args))


def run(args) -> list[dict]:
    repeats = max(1, int(getattr(args, "repeats", 5) or 5))
    mesh = bench_room()
    records = heightmap_records(mesh, repeats) + bev_records(mesh, repeats) + encoder_records(args)
    for r in records:
        if "ratio_to_bare" in r or "renders_per_s" in r:
            rate = f"{r['rays_per_s'] / 1e6:.2f} M rays/s" if "rays_per_s" in r else f"{r['renders_per_s']:.2f} renders/s"
            tqdm.write(f"  {r['what']:10s} {r.get('impl', r.get('variant')):28s} {rate}")
    return records
