"""Occupancy grids against boxes whose inside is known analytically."""

import numpy as np
import pytest
import trimesh

from scemos_jax.scene.heightmap import HeightMapSampler
from scemos_jax.scene.occupancy import OccupancySampler

G = 16


def box(cx, cy, cz, sx, sy, sz):
    return trimesh.creation.box((sx, sy, sz), transform=trimesh.transformations.translation_matrix((cx, cy, cz)))


def floor_quad():
    v = np.array([[-5, 0, -5], [5, 0, -5], [5, 0, 5], [-5, 0, 5]], float)
    return trimesh.Trimesh(v, [[0, 2, 1], [0, 3, 2]], process=False)


def voxel_centres(sampler, xz, yaw):
    """World (x, y, z) of voxel centres, float64 (N, g, g, g, 3), by the documented formula."""
    off = sampler.offsets
    out = np.zeros((len(xz), G, G, G, 3))
    for n, ((x0, z0), t) in enumerate(zip(xz, yaw)):
        f, l = np.array([np.sin(t), np.cos(t)]), np.array([np.cos(t), -np.sin(t)])
        p = np.array([x0, z0]) + off[:, None, None] * f + off[None, :, None] * l  # (g, g, 2)
        out[n, ..., 0] = p[..., 0][:, :, None]
        out[n, ..., 2] = p[..., 1][:, :, None]
        out[n, ..., 1] = sampler.levels[None, None, :]
    return out


def inside_boxes(p, boxes, margin=0.0):
    """Analytic inside test for axis-aligned boxes (cx, cy, cz, sx, sy, sz); margin shrinks them."""
    res = np.zeros(p.shape[:-1], bool)
    for cx, cy, cz, sx, sy, sz in boxes:
        res |= ((np.abs(p[..., 0] - cx) < sx / 2 - margin) & (np.abs(p[..., 1] - cy) < sy / 2 - margin)
                & (np.abs(p[..., 2] - cz) < sz / 2 - margin))
    return res


def near_boundary(p, boxes, tol=2e-3):
    return inside_boxes(p, [(b[0], b[1], b[2], b[3] + 2 * tol, b[4] + 2 * tol, b[5] + 2 * tol) for b in boxes]) & ~inside_boxes(
        p, [(b[0], b[1], b[2], b[3] - 2 * tol, b[4] - 2 * tol, b[5] - 2 * tol) for b in boxes])


# A table: a top slab at 0.70–0.75 m on four legs, open space under the top; a cabinet; two
# overlapping boxes (a sofa seat and back).
TABLE = [(0.0, 0.725, 0.0, 0.8, 0.05, 0.6)] + [(sx * 0.35, 0.35, sz * 0.25, 0.05, 0.7, 0.05) for sx in (-1, 1) for sz in (-1, 1)]
CABINET = [(0.9, 0.5, 0.6, 0.4, 1.0, 0.4)]
SOFA = [(-0.8, 0.22, -0.5, 0.8, 0.44, 0.5), (-0.8, 0.45, -0.7, 0.8, 0.9, 0.15)]
SOLIDS = TABLE + CABINET + SOFA


@pytest.fixture(scope="session")
def scene():
    return trimesh.util.concatenate([floor_quad()] + [box(*b) for b in SOLIDS])


@pytest.fixture(scope="session")
def sampler(scene):
    return OccupancySampler(scene, grid=G, radius=0.6, height=1.2)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_occupancy_matches_analytic_boxes(sampler, seed):
    rng = np.random.default_rng(seed)
    xz, yaw = rng.uniform(-0.6, 0.6, (8, 2)), rng.uniform(-np.pi, np.pi, 8)
    occ = sampler.sample(xz, yaw)
    p = voxel_centres(sampler, xz, yaw)
    want = inside_boxes(p, SOLIDS)
    ok = ~near_boundary(p, SOLIDS)
    assert occ.shape == (8, G, G, G) and occ.dtype == bool
    assert want[ok].sum() > 50
    np.testing.assert_array_equal(occ[ok], want[ok])


def test_table_top_is_not_a_height_map(sampler):
    # Under the table's centre the height map reads the top (0.75 m) but the voxels below are empty.
    occ = sampler.sample([[0.0, 0.0]], [0.0])[0]
    hm = HeightMapSampler(sampler.mesh, grid=G).sample([[0.0, 0.0]], [0.0])[0]
    c = G // 2
    assert abs(hm[c, c] - 0.75) < 1e-5
    k_top = np.nonzero((sampler.levels > 0.70) & (sampler.levels < 0.75))[0]
    k_under = np.nonzero(sampler.levels < 0.69)[0]
    assert occ[c, c, k_top].all()
    assert not occ[c, c, k_under].any()
    assert not occ[c, c, sampler.levels > 0.76].any()


def test_inward_room_shell_with_ceiling_leaves_room_empty():
    room = trimesh.creation.box((4, 2.5, 4), transform=trimesh.transformations.translation_matrix((0, 1.25, 0)))
    room.invert()  # normals point into the room, as in a room shell seen from inside
    cube = (0.3, 0.25, 0.0, 0.3, 0.5, 0.3)
    s = OccupancySampler(trimesh.util.concatenate([room, box(*cube)]), grid=G)
    occ = s.sample([[0.0, 0.0]], [0.0])
    p = voxel_centres(s, np.zeros((1, 2)), np.zeros(1))
    ok = ~near_boundary(p, [cube])
    np.testing.assert_array_equal(occ[ok], inside_boxes(p, [cube])[ok])


def test_empty_space_and_miss_columns_are_free():
    s = OccupancySampler(floor_quad(), grid=8)
    assert not s.sample([[0.0, 0.0], [20.0, 20.0]], [0.0, 1.0]).any()
