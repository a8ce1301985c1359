"""Bird's-eye-view RGB renders of a scene: the corner view (Mitsuba 3, the start marked), and
`make_bev_renderer`, which picks the view a config names ("corner" here, "overhead" in overhead.py).

Camera rule: of the four corners of the scene's bounding box in (x, z), take the one farthest from
the start; the eye sits beyond it (pushed out by 10 % of the corner's distance from the box centre)
and raised so that the line of sight to the start descends at ELEVATION_DEG; it looks at the start
on the floor. The field of view is the smallest (plus 5 %) that holds the whole clipped box.
Geometry above the ceiling cut is removed: faces wholly above it are dropped, vertices of faces
crossing it are lowered to it (walls become cut-high walls). Each colour group is one diffuse mesh.
Light, noise-free by construction: a directional sun (a delta light, exact with one emitter
sample, hard shadows) plus an ambient term: every surface emits AMBIENT × its albedo, with
emitter sampling weight 0 so only camera rays see it (a constant environment light would look
alike but needs many samples to stop speckling). The background is black; samples per pixel only
anti-alias edges, and they sit at the centres of a √spp × √spp grid in each pixel (a stratified
sampler without jitter), so a render draws no random numbers: every Mitsuba variant (scalar_rgb,
llvm_ad_rgb, cuda_ad_rgb), whose random streams differ, gives the same pixels for the same scene,
camera and spp. The marker (a disc at the root and an arrow along the heading, just above the
floor) is black and emits pure magenta, MARKER_RGB, so every pixel it covers reads (255, 0, 255).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from scemos_jax.errors import ScemosError
from scemos_jax.scene.face_colors import MARKER_RGB, scene_face_colors
from scemos_jax.scene.heightmap import HeightMapSampler
from scemos_jax.scene.mesh_io import load_mesh
from scemos_jax.scene.mitsuba_variant import select_variant

ELEVATION_DEG = 50.0
MARKER_DISC_RADIUS = 0.3       # metres
MARKER_ARROW_LENGTH = 1.0      # metres from the root to the arrow tip
MARKER_LIFT = 0.015            # metres above the surface under the start
AMBIENT = 0.45
SUN_IRRADIANCE = 1.9
SUN_DIRECTION = (0.35, -1.0, 0.25)
SAMPLER = "stratified-centres"  # recorded with cached BEVs: renders made otherwise are not reused
BEV_VIEWS = ("corner", "overhead")  # encoders.bev_view


def clip_below(vertices: np.ndarray, faces: np.ndarray, cut: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-face triangles (F', 3, 3) float32 with everything above y = cut removed, and the kept face ids (F',)."""
    tri = np.asarray(vertices, np.float64)[np.asarray(faces)]
    keep = np.nonzero(tri[:, :, 1].min(axis=1) < cut)[0]
    tri = tri[keep]
    tri[:, :, 1] = np.minimum(tri[:, :, 1], cut)
    return tri.astype(np.float32), keep


def camera_pose(lo: np.ndarray, hi: np.ndarray, start_xz: np.ndarray, floor_y: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Eye (3,), target (3,) and square field of view (degrees) by the camera rule in the module docstring."""
    corners = np.array([[x, z] for x in (lo[0], hi[0]) for z in (lo[2], hi[2])])
    corner = corners[np.argmax(np.linalg.norm(corners - start_xz, axis=1))]
    centre = np.array([(lo[0] + hi[0]) / 2, (lo[2] + hi[2]) / 2])
    eye_xz = corner + 0.1 * (corner - centre)
    ground = max(float(np.linalg.norm(eye_xz - start_xz)), 0.5)
    eye = np.array([eye_xz[0], floor_y + ground * np.tan(np.radians(ELEVATION_DEG)), eye_xz[1]])
    target = np.array([start_xz[0], floor_y, start_xz[1]])
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    box = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]) - eye
    depth = np.maximum(box @ forward, 1e-3)
    half = np.max(np.maximum(np.abs(box @ right), np.abs(box @ up)) / depth)
    fov = float(np.clip(np.degrees(2 * np.arctan(half * 1.05)), 20.0, 120.0))
    return eye, target, fov


def marker_triangles(start_xz: np.ndarray, yaw: float, y: float, segments: int = 24) -> np.ndarray:
    """Disc plus arrow, (T, 3, 3) float32, flat at height y, wound to face up (+y)."""
    f = np.array([np.sin(yaw), np.cos(yaw)])
    l = np.array([np.cos(yaw), -np.sin(yaw)])
    a = np.linspace(0, 2 * np.pi, segments + 1)
    ring = start_xz + MARKER_DISC_RADIUS * np.stack([np.cos(a), np.sin(a)], -1)
    tris = [[start_xz, ring[k + 1], ring[k]] for k in range(segments)]
    w, head = 0.08, 0.3
    s0, s1 = start_xz + f * MARKER_DISC_RADIUS * 0.8, start_xz + f * (MARKER_ARROW_LENGTH - head)
    tip = start_xz + f * MARKER_ARROW_LENGTH
    tris += [[s0 - w * l, s1 + w * l, s1 - w * l], [s0 - w * l, s0 + w * l, s1 + w * l]]
    tris += [[s1 - 2.6 * w * l, s1 + 2.6 * w * l, tip]]
    tri2 = np.asarray(tris, np.float64)
    # Flip any triangle whose normal would point down (winding depends on the heading).
    e1, e2 = tri2[:, 1] - tri2[:, 0], tri2[:, 2] - tri2[:, 0]
    down = (e1[:, 1] * e2[:, 0] - e1[:, 0] * e2[:, 1]) < 0  # y of cross((x,z)->(x,y,z)) sign
    tri2[down] = tri2[down][:, [0, 2, 1]]
    out = np.empty(tri2.shape[:2] + (3,), np.float32)
    out[..., 0], out[..., 1], out[..., 2] = tri2[..., 0], y, tri2[..., 1]
    return out


class BevRenderer:
    """Prepares one scene once and renders BEVs for many starts.

    scene: a trimesh with face colours, a dataset Scene (`.mesh`, `.objects`), or a mesh path.
    size: image side in pixels. ceiling_cut: metres. spp: samples per pixel. variant: a Mitsuba
    variant name, or None to select one (see `mitsuba_variant.select_variant`).
    """

    def __init__(self, scene: Any, size: int = 224, ceiling_cut: float = 2.0, spp: int = 4,
                 variant: str | None = None):
        if int(size) < 8:
            raise ScemosError(f"BEV size must be at least 8 pixels, got {size}")
        if int(spp) < 1 or round(np.sqrt(int(spp))) ** 2 != int(spp):
            raise ScemosError(f"BEV spp must be a perfect square (1, 4, 9, 16, ...: a grid of samples per pixel), got {spp}")
        import mitsuba as mi

        self.variant = select_variant(variant)
        mi.set_variant(self.variant)
        self._mi = mi
        self.size, self.ceiling_cut, self.spp = int(size), float(ceiling_cut), int(spp)
        mesh = load_mesh(scene)
        colors = scene_face_colors(scene, mesh)
        tri, kept = clip_below(mesh.vertices, mesh.faces, self.ceiling_cut)
        if len(tri) == 0:
            raise ScemosError(f"BEV: no scene geometry below the ceiling cut ({self.ceiling_cut} m)")
        self.lo, self.hi = tri.reshape(-1, 3).min(0).astype(np.float64), tri.reshape(-1, 3).max(0).astype(np.float64)
        self.floor_y = float(self.lo[1])
        self._surface = HeightMapSampler(mesh, grid=1, radius=0.01, ceiling_cut=self.ceiling_cut, threads=1)
        quantised = np.round(colors[kept] * 255).astype(np.int32)
        groups, inverse = np.unique(quantised, axis=0, return_inverse=True)
        self._shapes = {}
        for g, rgb in enumerate(groups):
            albedo = srgb_to_linear(rgb / 255.0)
            self._shapes[f"group_{g}"] = self._build_shape(f"group_{g}", tri[inverse.reshape(-1) == g], {
                "bsdf": mi.load_dict({"type": "diffuse", "reflectance": {"type": "rgb", "value": albedo.tolist()}}),
                "emitter": _camera_only_emitter(mi, AMBIENT * albedo),
            })
        self._sun = mi.load_dict({"type": "directional", "direction": list(SUN_DIRECTION),
                                  "irradiance": {"type": "rgb", "value": SUN_IRRADIANCE}})

    def _build_shape(self, name: str, tri: np.ndarray, extra: dict):
        mi = self._mi
        props = mi.Properties()
        for key, value in extra.items():
            props[key] = value
        n = len(tri)
        mesh = mi.Mesh(name, 3 * n, n, props=props, has_vertex_normals=False)
        params = mi.traverse(mesh)
        vtype, ftype = type(params["vertex_positions"]), type(params["faces"])
        params["vertex_positions"] = vtype(np.ascontiguousarray(tri, np.float32).reshape(-1))
        params["faces"] = ftype(np.arange(3 * n, dtype=np.uint32))
        params.update()
        return mesh

    def render(self, start_xz: Any, start_yaw: float, seed: int = 0) -> np.ndarray:
        """RGB image (size, size, 3) uint8 for a start at world (x, z) metres with heading start_yaw radians.
        `seed` is passed to Mitsuba but decides nothing (the sample positions are fixed)."""
        mi = self._mi
        mi.set_variant(self.variant)
        start = np.asarray(start_xz, np.float64).reshape(-1)
        if start.shape != (2,) or not np.isfinite(start).all() or not np.isfinite(start_yaw):
            raise ScemosError(f"BEV start must be a finite (x, z) and yaw, got {start_xz!r}, {start_yaw!r}")
        surface = float(self._surface.sample(start[None], np.zeros(1))[0].max())
        marker_y = max(surface, self.floor_y) + MARKER_LIFT
        eye, target, fov = camera_pose(self.lo, self.hi, start, self.floor_y)
        marker = self._build_shape("marker", marker_triangles(start, float(start_yaw), marker_y), {
            "bsdf": mi.load_dict({"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.0}}),
            "emitter": _camera_only_emitter(mi, np.asarray(MARKER_RGB)),
        })
        sensor = {"type": "perspective", "fov": fov, "fov_axis": "x",
                  "to_world": mi.ScalarTransform4f().look_at(origin=eye.tolist(), target=target.tolist(), up=[0, 1, 0])}
        return self.render_through(sensor, {"marker": marker}, seed)

    def render_through(self, sensor: dict, extra_shapes: dict, seed: int = 0) -> np.ndarray:
        """The prepared scene (plus `extra_shapes`) seen by a Mitsuba sensor dict without film and
        sampler (this renderer's are added): uint8 (size, size, 3). Other cameras use it to compare."""
        mi = self._mi
        mi.set_variant(self.variant)
        sensor = {**sensor,
                  "film": {"type": "hdrfilm", "width": self.size, "height": self.size, "rfilter": {"type": "box"},
                           "pixel_format": "rgb"},
                  "sampler": {"type": "stratified", "sample_count": self.spp, "jitter": False}}
        scene = mi.load_dict({
            "type": "scene",
            "integrator": {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0},
            "sensor": sensor, "sun": self._sun, **extra_shapes, **self._shapes,
        })
        linear = np.asarray(mi.render(scene, seed=int(seed), spp=self.spp), np.float64)[..., :3]
        return np.clip(np.round(linear_to_srgb(linear) * 255.0), 0, 255).astype(np.uint8)


def _camera_only_emitter(mi, radiance: np.ndarray):
    # Weight 0: never chosen for light sampling (which would add noise), still seen by camera rays.
    return mi.load_dict({"type": "area", "radiance": {"type": "rgb", "value": np.asarray(radiance).tolist()},
                         "sampling_weight": 0.0})


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    c = np.clip(np.asarray(c, np.float64), 0.0, None)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)


def make_bev_renderer(scene: Any, view: str = "corner", size: int = 224, ceiling_cut: float = 2.0, spp: int = 4,
                      variant: str | None = None, extent: float | None = None):
    """The renderer of `view` for one scene; either has `.render(start_xz, start_yaw, seed) -> uint8 (S, S, 3)`.
    variant: the corner view's Mitsuba variant. extent: the overhead view's side in metres."""
    if view == "corner":
        return BevRenderer(scene, size=size, ceiling_cut=ceiling_cut, spp=spp, variant=variant)
    if view == "overhead":
        from scemos_jax.scene.overhead import DEFAULT_EXTENT, OverheadRenderer

        return OverheadRenderer(scene, size=size, ceiling_cut=ceiling_cut, spp=spp,
                                extent=DEFAULT_EXTENT if extent is None else float(extent))
    raise ScemosError(f"BEV view must be one of {', '.join(BEV_VIEWS)} (encoders.bev_view, scemos bev --view), got {view!r}")


def render_bev(scene: Any, start_xz: Any, start_yaw: float, size: int = 224, ceiling_cut: float = 2.0,
               spp: int = 4, seed: int = 0, variant: str | None = None, view: str = "corner",
               extent: float | None = None) -> np.ndarray:
    """One BEV render, (size, size, 3) uint8; see `make_bev_renderer` (reuse a renderer for many starts)."""
    return make_bev_renderer(scene, view, size=size, ceiling_cut=ceiling_cut, spp=spp, variant=variant,
                             extent=extent).render(start_xz, start_yaw, seed=seed)
