"""Height maps against closed-form box scenes and trimesh's pure-Python ray caster."""

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings, strategies as st

from scemos_jax.errors import ScemosError
from scemos_jax.scene.heightmap import HeightMapSampler, cell_offsets

# Boxes (centre x, z, size x, z, top height); footprints do not overlap.
BOXES = [(1.0, 1.0, 0.8, 0.6, 0.45), (-1.2, 0.5, 0.5, 1.0, 0.75), (0.3, -1.0, 1.2, 0.4, 1.1)]
FLOOR = (8.0, 8.0)


def box(cx, cz, sx, sz, top, bottom=0.0):
    return trimesh.creation.box((sx, top - bottom, sz), transform=trimesh.transformations.translation_matrix(
        (cx, (top + bottom) / 2, cz)))


def floor_quad(y=0.0):
    hx, hz = FLOOR[0] / 2, FLOOR[1] / 2
    v = np.array([[-hx, y, -hz], [hx, y, -hz], [hx, y, hz], [-hx, y, hz]])
    return trimesh.Trimesh(v, [[0, 2, 1], [0, 3, 2]], process=False)


@pytest.fixture(scope="session")
def box_scene():
    lamp = box(0.0, 0.0, 3.0, 3.0, 2.6, bottom=2.4)  # above the 2.0 m cut: must be ignored
    return trimesh.util.concatenate([floor_quad()] + [box(*b) for b in BOXES] + [lamp])


@pytest.fixture(scope="session")
def box_sampler(box_scene):
    return HeightMapSampler(box_scene, grid=16, radius=0.6, ceiling_cut=2.0)


def expected_heights(x, z):
    """Closed-form height (float64) of the box scene at world points x, z."""
    h = np.zeros(np.shape(x))  # the floor is at y = 0, and so is a miss
    for cx, cz, sx, sz, top in BOXES:
        inside = (np.abs(x - cx) < sx / 2) & (np.abs(z - cz) < sz / 2)
        h = np.where(inside, top, h)
    return h


def reference_points(xz, yaw, grid, radius):
    """float64 world points by the explicit body-frame formula (docs/conventions.md), looping over cells."""
    off = cell_offsets(grid, radius)
    pts = np.zeros((len(xz), grid, grid, 2))
    for n in range(len(xz)):
        f = np.array([np.sin(yaw[n]), np.cos(yaw[n])])
        l = np.array([np.cos(yaw[n]), -np.sin(yaw[n])])
        for i in range(grid):
            for j in range(grid):
                pts[n, i, j] = xz[n] + off[i] * f + off[j] * l
    return pts


def test_cell_offsets_formula():
    np.testing.assert_allclose(cell_offsets(4, 0.6), [-0.45, -0.15, 0.15, 0.45])


def test_sample_points_match_design_formula(box_sampler):
    rng = np.random.default_rng(1)
    xz, yaw = rng.uniform(-2, 2, (5, 2)), rng.uniform(-np.pi, np.pi, 5)
    np.testing.assert_allclose(box_sampler.sample_points(xz, yaw), reference_points(xz, yaw, 16, 0.6), atol=1e-6)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_random_poses_match_closed_form(box_sampler, seed):
    rng = np.random.default_rng(seed)
    xz = rng.uniform(-2.0, 2.0, (64, 2))
    yaw = rng.uniform(-np.pi, np.pi, 64)
    got = box_sampler.sample(xz, yaw)
    pts = reference_points(xz, yaw, 16, 0.6) if seed % 5 == 0 else box_sampler.sample_points(xz, yaw).astype(np.float64)
    want = expected_heights(pts[..., 0], pts[..., 1])
    # Cell centres within 1 mm of a box edge may round either way in float32.
    near_edge = np.zeros(want.shape, bool)
    for cx, cz, sx, sz, _ in BOXES:
        dx, dz = np.abs(pts[..., 0] - cx) - sx / 2, np.abs(pts[..., 1] - cz) - sz / 2
        near_edge |= ((np.abs(dx) < 1e-3) & (dz < 1e-3)) | ((np.abs(dz) < 1e-3) & (dx < 1e-3))
    assert got.shape == (64, 16, 16) and got.dtype == np.float32
    np.testing.assert_allclose(got[~near_edge], want[~near_edge], atol=1e-5)


def test_orientation_box_ahead_left_is_high_rows_high_columns():
    # Body at origin, yaw 90°: forward = +x, left = -z. A box ahead-left sits at x > 0, z < 0.
    scene = trimesh.util.concatenate([floor_quad(), box(0.4, -0.4, 0.3, 0.3, 0.5)])
    hm = HeightMapSampler(scene, grid=8, radius=0.6).sample([[0.0, 0.0]], [np.pi / 2])[0]
    rows, cols = np.nonzero(hm > 0.25)
    assert len(rows) > 0 and rows.min() >= 4 and cols.min() >= 4
    # Same box, yaw 0 (forward +z, left +x): the box is behind-left -> low rows, high columns.
    hm0 = HeightMapSampler(scene, grid=8, radius=0.6).sample([[0.0, 0.0]], [0.0])[0]
    rows0, cols0 = np.nonzero(hm0 > 0.25)
    assert rows0.max() <= 3 and cols0.min() >= 4


def test_lamp_above_cut_ignored_and_misses_are_zero(box_sampler):
    # Under the lamp (x, z in [-1.5, 1.5]) the floor shows; off the floor (x = 10) rays miss.
    hm = box_sampler.sample([[0.0, 0.0], [10.0, 10.0]], [0.3, 0.0])
    assert np.all(hm[0] < 1.2)
    np.testing.assert_array_equal(hm[1], 0.0)


def test_a_solid_through_the_cut_reads_the_cut():
    # The ray starts inside the slab (y = 1.2) and first hits its bottom face, from inside: the cell is
    # solid up to the cut, so it reads 1.2 (a wall taller than the cut is not bare floor).
    scene = trimesh.util.concatenate([floor_quad(0.1), box(0.0, 0.0, 3.0, 3.0, 1.5, bottom=1.0)])
    hm = HeightMapSampler(scene, grid=4, ceiling_cut=1.2).sample([[0.0, 0.0]], [0.0])
    np.testing.assert_allclose(hm, 1.2, atol=1e-6)
    # Walls 2.6 m tall, one on the floor, one sunk through it (its floor face is hit first going down):
    # their cells read the 2 m cut, the floor beside them 0.1; a lamp above the cut changes nothing.
    rows = cell_offsets(8, 0.6)  # forward offsets: +z at yaw 0, so a wall at z in [0.4, 0.6] is row 7
    for bottom in (0.1, -0.2):
        room = trimesh.util.concatenate([floor_quad(0.1), box(0.0, 0.5, 3.0, 0.2, 2.6, bottom=bottom),
                                         box(0.0, -0.3, 3.0, 0.3, 2.6, bottom=2.4)])
        hm = HeightMapSampler(room, grid=8, radius=0.6, ceiling_cut=2.0).sample([[0.0, 0.0]], [0.0])
        assert np.allclose(hm[0][rows > 0.45], 2.0) and np.allclose(hm[0][rows < 0.35], 0.1), bottom


def sloped_scene():
    rng = np.random.default_rng(7)
    # Random height field with slopes: a grid of triangles with jittered heights.
    n = 12
    gx, gz = np.meshgrid(np.linspace(-1.5, 1.5, n), np.linspace(-1.5, 1.5, n), indexing="ij")
    gy = 0.3 + 0.25 * np.sin(2 * gx) * np.cos(3 * gz) + rng.uniform(0, 0.05, gx.shape)
    verts = np.stack([gx, gy, gz], -1).reshape(-1, 3)
    faces = []
    for a in range(n - 1):
        for b in range(n - 1):
            p, q, r, s = a * n + b, (a + 1) * n + b, (a + 1) * n + b + 1, a * n + b + 1
            faces += [[p, s, q], [q, s, r]]
    ramp = trimesh.Trimesh(verts, faces, process=False)
    wedge = trimesh.creation.cone(0.4, 1.2, sections=24)
    wedge.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    wedge.apply_translation((0.8, 0.3, -0.6))
    return trimesh.util.concatenate([ramp, wedge])


def test_parity_with_trimesh_ray_triangle_on_slopes():
    pytest.importorskip("rtree")
    from trimesh.ray.ray_triangle import RayMeshIntersector

    mesh = sloped_scene()
    sampler = HeightMapSampler(mesh, grid=16, radius=0.6, ceiling_cut=2.0)
    rng = np.random.default_rng(3)
    xz, yaw = rng.uniform(-1.2, 1.2, (6, 2)), rng.uniform(-np.pi, np.pi, 6)
    got = sampler.sample(xz, yaw)
    origins = sampler.ray_origins(xz, yaw).astype(np.float64)
    dirs = np.tile([0.0, -1.0, 0.0], (len(origins), 1))
    locs, ray_idx, _ = RayMeshIntersector(mesh).intersects_location(origins, dirs, multiple_hits=True)
    want = np.zeros(len(origins))
    # Highest hit below the cut per ray.
    np.maximum.at(want, ray_idx, locs[:, 1])
    assert (want > 0).mean() > 0.5
    np.testing.assert_allclose(got.reshape(-1), want, atol=1e-4)


def test_bad_pose_shapes(box_sampler):
    with pytest.raises(ScemosError, match="shape"):
        box_sampler.sample(np.zeros((3, 3)), np.zeros(3))
    with pytest.raises(ScemosError, match="yaw"):
        box_sampler.sample(np.zeros((3, 2)), np.zeros(2))
    with pytest.raises(ScemosError, match="finite"):
        box_sampler.sample([[np.nan, 0.0]], [0.0])


def test_threaded_equals_single_thread(box_scene):
    rng = np.random.default_rng(5)
    xz, yaw = rng.uniform(-2, 2, (200, 2)), rng.uniform(-np.pi, np.pi, 200)
    a = HeightMapSampler(box_scene, grid=16, threads=1).sample(xz, yaw)
    b = HeightMapSampler(box_scene, grid=16, threads=2).sample(xz, yaw)  # 51200 rays: two chunks
    np.testing.assert_array_equal(a, b)
