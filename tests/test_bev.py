"""BEV renders (Mitsuba scalar_rgb): marker, colours, ceiling cut, camera rule, determinism, variants, CLI."""

import json
import os

import numpy as np
import pytest
import trimesh

from scemos_jax.errors import ScemosError
from scemos_jax.scene import mitsuba_variant
from scemos_jax.scene.bev import BevRenderer, camera_pose, clip_below, marker_triangles, render_bev
from scemos_jax.scene.face_colors import LABEL_COLORS, MARKER_RGB, keep_off_marker, scene_face_colors

SIZE, SPP = 96, 4
RED, BLUE = (0.9, 0.1, 0.1), (0.1, 0.2, 0.9)


def box(c, s, rgb=None):
    b = trimesh.creation.box(s, transform=trimesh.transformations.translation_matrix(c))
    if rgb is not None:
        b.visual.face_colors = (np.array(list(rgb) + [1.0]) * 255).astype(np.uint8)
    return b


def room(with_ceiling=True):
    grey = (0.8, 0.8, 0.78)
    parts = [box((0, -0.05, 0), (6, 0.1, 5), grey),
             box((-3.05, 1.25, 0), (0.1, 2.5, 5), grey), box((3.05, 1.25, 0), (0.1, 2.5, 5), grey),
             box((0, 1.25, -2.55), (6.2, 2.5, 0.1), grey), box((0, 1.25, 2.55), (6.2, 2.5, 0.1), grey),
             box((-2, 0.22, -1.8), (1.8, 0.44, 0.8), BLUE), box((2, 0.37, 1.2), (1, 0.75, 0.6), RED)]
    if with_ceiling:
        parts.append(box((0, 2.55, 0), (6.2, 0.1, 5.2), (0.95, 0.95, 0.95)))
    return trimesh.util.concatenate(parts)


@pytest.fixture(scope="session")
def renderer():
    return BevRenderer(room(), size=SIZE, spp=SPP, variant="scalar_rgb")


def is_marker(img):
    return np.all(img == np.round(np.array(MARKER_RGB) * 255).astype(np.uint8), axis=-1)


def hue_mask(img, rgb):
    """Pixels whose dominant channel matches the colour's and that are clearly saturated."""
    f = img.astype(float)
    k = int(np.argmax(rgb))
    others = [c for c in range(3) if c != k]
    return (f[..., k] > 60) & (f[..., k] > 1.8 * f[..., others].max(-1))


def test_render_shape_determinism_and_marker(renderer):
    a = renderer.render((0.5, 0.3), 0.7, seed=3)
    b = renderer.render((0.5, 0.3), 0.7, seed=3)
    assert a.shape == (SIZE, SIZE, 3) and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)
    assert is_marker(a).sum() >= 10
    assert hue_mask(a, RED).sum() > 10 and hue_mask(a, BLUE).sum() > 10


def test_render_draws_no_random_numbers(renderer):
    # Samples sit at fixed positions in each pixel, so the seed decides nothing (and no variant's
    # random stream can change the pixels).
    np.testing.assert_array_equal(renderer.render((0.5, 0.3), 0.7, seed=0), renderer.render((0.5, 0.3), 0.7, seed=7))


def test_spp_must_be_a_square_grid():
    with pytest.raises(ScemosError, match="perfect square"):
        BevRenderer(room(), size=SIZE, spp=2, variant="scalar_rgb")


def test_scalar_and_llvm_variants_render_the_same_bev(renderer):
    """One BEV across machines: a machine without libLLVM >= 17 renders with scalar_rgb, one with it
    with llvm_ad_rgb; the planner must see the same image on both."""
    mitsuba_variant.prefer_newest_llvm()
    if "llvm_ad_rgb" not in mitsuba_variant.installed_variants() or not mitsuba_variant.variant_works("llvm_ad_rgb"):
        pytest.skip("llvm_ad_rgb does not render here (needs libLLVM >= 17, e.g. apt-get install libllvm19)")
    llvm = BevRenderer(room(), size=SIZE, spp=SPP, variant="llvm_ad_rgb")
    for start, yaw in (((0.5, 0.3), 0.7), ((-2.0, 1.5), -2.5)):
        a = renderer.render(start, yaw).astype(int)
        b = llvm.render(start, yaw).astype(int)
        diff = np.abs(a - b).max(axis=-1)
        # Only where a sample grazes an edge may the two ray tracers' float32 round-off disagree.
        assert (diff > 2).mean() <= 0.005, f"{(diff > 2).mean():.2%} of pixels differ by more than 2 levels"
        assert diff.mean() < 0.5


def test_marker_follows_start_and_heading(renderer):
    # The camera aims at the start, so the disc sits at the image centre wherever the start is.
    for start in [(-1.0, 0.5), (1.5, -1.0)]:
        ys, xs = np.nonzero(is_marker(renderer.render(start, 0.0)))
        assert len(xs) > 5 and np.hypot(xs.mean() - SIZE / 2, ys.mean() - SIZE / 2) < 0.1 * SIZE
    m0 = is_marker(renderer.render((0.0, 0.0), 0.0))
    m1 = is_marker(renderer.render((0.0, 0.0), np.pi))
    assert (m0 ^ m1).sum() > 0.2 * m0.sum()


def test_ceiling_cut_reveals_the_room():
    # Without the cut the camera above the room would see only the ceiling: no object colours.
    cut = render_bev(room(), (0.0, 0.0), 0.0, size=SIZE, spp=SPP, variant="scalar_rgb", ceiling_cut=2.0)
    uncut = render_bev(room(), (0.0, 0.0), 0.0, size=SIZE, spp=SPP, variant="scalar_rgb", ceiling_cut=10.0)
    assert hue_mask(cut, RED).sum() > 10
    assert hue_mask(uncut, RED).sum() == 0


def test_clip_below_drops_and_lowers():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 3, 0], [0, 2.5, 1], [1, 2.5, 1], [1, 3, 1]], float)
    tri, kept = clip_below(v, np.array([[0, 1, 2], [3, 4, 5]]), 2.0)
    np.testing.assert_array_equal(kept, [0])
    assert tri[:, :, 1].max() == pytest.approx(2.0)


def test_camera_rule_farthest_corner_looks_at_start():
    lo, hi = np.array([-3.0, 0.0, -2.0]), np.array([3.0, 2.0, 2.0])
    eye, target, fov = camera_pose(lo, hi, np.array([2.0, 1.5]), 0.0)
    assert eye[0] < -3.0 and eye[2] < -2.0 and eye[1] > 2.0
    np.testing.assert_allclose(target, [2.0, 0.0, 1.5])
    assert 20.0 <= fov <= 120.0


def test_marker_faces_up():
    tri = marker_triangles(np.array([0.3, -0.2]), 1.1, 0.05).astype(np.float64)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all(n[:, 1] > 0)
    assert np.allclose(tri[:, :, 1], 0.05)


def test_colours_from_labels_and_marker_reserved():
    class Obj:
        def __init__(self, iid, label, color=None):
            self.instance_id, self.label, self.color = iid, label, color

    mesh = trimesh.util.concatenate([box((0, 0, 0), (1, 1, 1)), box((2, 0, 0), (1, 1, 1))])

    class Scene:
        objects = [Obj(0, "Sofa"), Obj(1, "bed")]
        face_instance = np.repeat([0, 1], 12)

    Scene.mesh = mesh
    colors = scene_face_colors(Scene(), mesh)
    np.testing.assert_allclose(colors[:12], np.tile(LABEL_COLORS["sofa"], (12, 1)))
    np.testing.assert_allclose(colors[12:], np.tile(LABEL_COLORS["bed"], (12, 1)))
    pulled = keep_off_marker(np.array([[1.0, 0.0, 1.0], [0.9, 0.1, 0.95], [0.2, 0.3, 0.4]]))
    assert np.all(np.linalg.norm(pulled[:2] - np.array(MARKER_RGB), axis=1) >= 0.35)
    np.testing.assert_allclose(pulled[2], [0.2, 0.3, 0.4])


def test_variant_override_and_unknown(monkeypatch):
    monkeypatch.setenv(mitsuba_variant.ENV_OVERRIDE, "scalar_rgb")
    assert mitsuba_variant.select_variant() == "scalar_rgb"
    with pytest.raises(ScemosError, match="not installed"):
        mitsuba_variant.select_variant("no_such_variant")


def test_probe_runs_once_and_is_cached(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv(mitsuba_variant.ENV_OVERRIDE, raising=False)
    works = mitsuba_variant.variant_works("llvm_ad_rgb")  # a real subprocess probe (aborts on LLVM 15/16)
    with open(mitsuba_variant.probe_cache_path()) as f:
        cache = json.load(f)
    (key,) = cache
    assert key.startswith("llvm_ad_rgb|mitsuba=") and cache[key]["ok"] is works

    def fail(*_a, **_k):
        raise AssertionError("probe ran again despite the cache")

    monkeypatch.setattr(mitsuba_variant, "run_probe", fail)
    assert mitsuba_variant.variant_works("llvm_ad_rgb") is works
    assert mitsuba_variant.select_variant() in mitsuba_variant.PREFERENCE


def test_bev_command_on_a_written_dataset(tmp_path):
    from scemos_jax.cli import main
    from scemos_jax.dataset.types import Annotation, SceneMesh, SceneObject
    from scemos_jax.dataset.writer import DatasetWriter
    import imageio.v3 as iio

    mesh = room(with_ceiling=False)
    face_instance = np.full(len(mesh.faces), -1, np.int32)
    face_instance[-24:-12], face_instance[-12:] = 0, 1  # the sofa and the table boxes
    objects = [SceneObject(0, "sofa", "blue sofa", BLUE, (-2.9, 0, -2.2), (-1.1, 0.44, -1.4)),
               SceneObject(1, "table", "red table", RED, (1.5, 0, 0.9), (2.5, 0.75, 1.5))]
    data = tmp_path / "data"
    with DatasetWriter(str(data), name="bevtest", source="synthetic") as w:
        w.add_scene("scene_000", SceneMesh(mesh.vertices.astype(np.float32), mesh.faces.astype(np.int32), face_instance),
                    objects, "train")
        w.add_sequence("seq_000", "scene_000", np.zeros((4, 22, 3), np.float32), 30.0,
                       [Annotation(0, 4, "stand still", "idle")])
    out = tmp_path / "bev.png"
    rc = main(["bev", str(data), "scene_000", "--start", "0.5,0.2", "--yaw", "30", "--out", str(out),
               "--size", "64", "--spp", "4", "--variant", "scalar_rgb"])
    assert rc == 0 and out.exists()
    img = iio.imread(out)
    assert img.shape == (64, 64, 3) and is_marker(img).sum() > 0 and hue_mask(img, RED).sum() > 0
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".bev.")]
    assert main(["bev", str(data), "scene_000", "--start", "oops", "--out", str(out)]) == 2
    top = tmp_path / "top.png"
    assert main(["bev", str(data), "scene_000", "--start", "0.5,0.2", "--yaw", "30", "--out", str(top),
                 "--size", "32", "--view", "overhead", "--extent", "6"]) == 0
    img = iio.imread(top)
    assert img.shape == (32, 32, 3) and hue_mask(img, RED).sum() > 0 and not is_marker(img).any()
    assert main(["bev", str(data), "scene_000", "--start", "0.5,0.2", "--out", str(tmp_path / "new.png"),
                 "--view", "sideways"]) == 2
    # An existing --out is the user's file: replaced only with --overwrite.
    before = top.read_bytes()
    assert main(["bev", str(data), "scene_000", "--start", "0.5,0.2", "--out", str(top), "--size", "32"]) == 2
    assert top.read_bytes() == before
    assert main(["bev", str(data), "scene_000", "--start", "0.5,0.2", "--out", str(top), "--size", "32",
                 "--view", "overhead", "--overwrite"]) == 0


# ------------------------------------------------------------------ the overhead view (Embree)

from scemos_jax.scene.overhead import OverheadRenderer  # noqa: E402

OV = 64


def open_room(side=7.0, extra=()):
    """A square room [-side/2, side/2]² without a ceiling: grey floor, 2.5 m walls, extra boxes."""
    grey, h = (0.8, 0.8, 0.78), 2.5
    half = side / 2
    parts = [box((0, -0.05, 0), (side, 0.1, side), grey),
             box((-half - 0.05, h / 2, 0), (0.1, h, side + 0.2), grey), box((half + 0.05, h / 2, 0), (0.1, h, side + 0.2), grey),
             box((0, h / 2, -half - 0.05), (side, h, 0.1), grey), box((0, h / 2, half + 0.05), (side, h, 0.1), grey)]
    return trimesh.util.concatenate(parts + [box(*b) for b in extra])


def differing(a, b, levels=2):
    return (np.abs(a.astype(int) - b.astype(int)).max(axis=-1) > levels).mean()


@pytest.fixture(scope="session")
def overhead():
    # A blue sofa-like box behind-right of a start at (0.5, -0.3), a red table ahead-left: nothing symmetric.
    return OverheadRenderer(room(with_ceiling=False), size=OV, extent=8.0, spp=4)


def test_overhead_turns_with_the_heading(overhead):
    # Heading-up: turning the body turns the image by the same angle about its centre, and a room
    # turned by 180° about the start looks like the original seen with the turned heading.
    start = np.array([0.5, -0.3])
    for yaw in (0.0, 0.7, -2.2):
        img = overhead.render(start, yaw)
        assert differing(overhead.render(start, yaw + np.pi), np.rot90(img, 2)) < 0.01
        assert differing(overhead.render(start, yaw + np.pi / 2), np.rot90(img, -1)) < 0.01
        assert differing(img, np.rot90(img, 2)) > 0.1  # the test can fail: the room is not symmetric
    turned = room(with_ceiling=False)
    turned.apply_transform(trimesh.transformations.rotation_matrix(np.pi, [0, 1, 0], [start[0], 0, start[1]]))
    turned_view = OverheadRenderer(turned, size=OV, extent=8.0, spp=4)
    assert differing(turned_view.render(start, 0.7), overhead.render(start, 0.7 + np.pi)) < 0.01


def test_overhead_axes_are_ahead_up_and_left_left():
    red = ((0.0, 0.4, 2.0), (1.0, 0.8, 1.0), RED)    # 2 m ahead of a start at the origin facing +z
    blue = ((2.0, 0.4, 0.0), (1.0, 0.8, 1.0), BLUE)  # 2 m to its left (+x)
    img = OverheadRenderer(open_room(extra=[red, blue]), size=OV, extent=8.0, spp=1).render((0.0, 0.0), 0.0)
    ys, xs = np.nonzero(hue_mask(img, RED))
    assert len(ys) > 20 and ys.mean() == pytest.approx(OV / 2 - 2.0 / 8.0 * OV, abs=1) and xs.mean() == pytest.approx(OV / 2, abs=1)
    ys, xs = np.nonzero(hue_mask(img, BLUE))
    assert len(ys) > 20 and xs.mean() == pytest.approx(OV / 2 - 2.0 / 8.0 * OV, abs=1) and ys.mean() == pytest.approx(OV / 2, abs=1)


def test_overhead_shades_by_height_and_shows_cut_walls():
    img = OverheadRenderer(open_room(side=6.0), size=OV, extent=8.0, spp=1).render((0.0, 0.0), 0.0).astype(int)
    # Pixel column c covers the body's right offset ((c + 0.5)/64 · 2 − 1) · 4 m: column 7 is at 3.06 m
    # to the left, inside the 10 cm wall at 3.0-3.1 m; column 0 is beyond it.
    floor, wall, outside = img[OV // 2, OV // 2], img[OV // 2, 7], img[OV // 2, 0]
    # Walls taller than the cut are seen at the cut (full brightness), the floor darker, outside black.
    assert wall[0] > floor[0] + 40 and outside.max() == 0


def test_overhead_room_fills_most_of_the_image():
    # A 7 m room, the start in its middle: the 8 m view is (7.2 / 8)² ≈ 81 % room; the corner view of
    # the same room and start (Mitsuba, the whole box in a perspective frame) covers far less.
    scene = open_room(side=7.0, extra=[((1.5, 0.4, 1.0), (1.0, 0.8, 1.0), RED)])
    top = OverheadRenderer(scene, size=OV, extent=8.0, spp=1).render((0.2, -0.1), 0.4)
    fill = (top.max(axis=-1) > 0).mean()
    assert fill == pytest.approx((7.2 / 8.0) ** 2, abs=0.06)
    corner = render_bev(scene, (0.2, -0.1), 0.4, size=OV, spp=1, variant="scalar_rgb")
    assert (corner.max(axis=-1) > 0).mean() < 0.6 * fill
    assert hue_mask(top, RED).sum() > 1.5 * hue_mask(corner, RED).sum()  # 64 against 36 pixels here


def test_overhead_is_deterministic_and_checks_its_inputs(overhead):
    np.testing.assert_array_equal(overhead.render((0.5, 0.3), 0.7, seed=0), overhead.render((0.5, 0.3), 0.7, seed=9))
    with pytest.raises(ScemosError, match="perfect square"):
        OverheadRenderer(room(), spp=2)
    with pytest.raises(ScemosError, match="bev_extent"):
        OverheadRenderer(room(), extent=0.0)
    with pytest.raises(ScemosError, match="finite"):
        overhead.render((np.nan, 0.0), 0.0)


def test_cache_key_includes_the_view():
    from ml_collections import ConfigDict

    from scemos_jax.features import cache

    def inputs(**enc_data):
        c = ConfigDict({"data": {"bev_size": 64, "bev_capture_stride": 12, "bev_spp": 4, "bev_extent": 8.0},
                        "scene": {"ceiling_cut": 2.0}, "encoders": {"bev_view": "corner"}})
        for key, value in enc_data.items():
            block, name = key.split("__")
            c[block][name] = value
        return cache.part_inputs(c, "bev", identity="d")

    corner, top = inputs(), inputs(encoders__bev_view="overhead")
    assert "view" not in corner and "variant" in corner  # the corner key as before the overhead view existed
    assert top["view"] == "overhead" and top["extent"] == 8.0 and "variant" not in top
    assert cache.hash_inputs(top) != cache.hash_inputs(inputs(encoders__bev_view="overhead", data__bev_extent=6.0))
    with pytest.raises(ScemosError, match="encoders.bev_view"):
        inputs(encoders__bev_view="sideways")
