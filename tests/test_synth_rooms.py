"""Procedural rooms: determinism, non-overlap, affordances against ray casts, sdf against a brute-force reference."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from scemos_jax.sources.procedural.colors import CATEGORY_HUES
from scemos_jax.sources.procedural.furniture import CATEGORIES
from scemos_jax.sources.procedural.room import CEILING_CUT, Box, FreeSpaceGrid, Room, make_room
from scemos_jax.sources.procedural.room_geometry import (points_in_polygon, rect_quad, rects_overlap, signed_area_xz,
                                                     triangulate_polygon)
from scemos_jax.errors import ScemosError

N_ROOMS = 12


@pytest.fixture(scope="session")
def rooms() -> list[Room]:
    return [make_room(np.random.default_rng(seed), f"scene_{seed:03d}") for seed in range(N_ROOMS)]


@pytest.fixture(scope="session")
def meshes(rooms) -> list[trimesh.Trimesh]:
    return [trimesh.Trimesh(r.mesh.vertices, r.mesh.faces, process=False) for r in rooms]


def _ray_heights(mesh: trimesh.Trimesh, xz: np.ndarray, y0: float) -> np.ndarray:
    """y of the first surface hit by a ray from (x, y0, z) straight down; 0 where nothing is hit."""
    origins = np.stack([xz[:, 0], np.full(len(xz), y0), xz[:, 1]], axis=1)
    dirs = np.tile([0.0, -1.0, 0.0], (len(xz), 1))
    locs, idx, _ = mesh.ray.intersects_location(origins, dirs, multiple_hits=True)
    out = np.full(len(xz), -np.inf)
    np.maximum.at(out, idx, locs[:, 1])
    return np.where(np.isfinite(out), out, 0.0)


def _reference_sdf(points: np.ndarray, boxes: list[Box]) -> np.ndarray:
    """Float64 brute force, box by box: clamp to the box for the outside distance, nearest face inside."""
    best = np.full(len(points), np.inf)
    for b in boxes:
        c, s = np.cos(b.yaw), np.sin(b.yaw)
        rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        local = (points - b.center) @ rot
        clamped = np.clip(local, -b.half_size, b.half_size)
        outside = np.linalg.norm(local - clamped, axis=1)
        inside = np.all(np.abs(local) <= b.half_size, axis=1)
        depth = np.min(b.half_size - np.abs(local), axis=1)
        best = np.minimum(best, np.where(inside, -depth, outside))
    return best


def _all_affordances(room: Room):
    for o in room.objects:
        for kind, a in o.affordances.items():
            yield o, kind, a


def test_same_seed_gives_identical_room():
    a = make_room(np.random.default_rng(123), "s")
    b = make_room(np.random.default_rng(123), "s")
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(a.mesh.faces, b.mesh.faces)
    np.testing.assert_array_equal(a.mesh.face_instance, b.mesh.face_instance)
    np.testing.assert_array_equal(a.free.free, b.free.free)
    assert json.dumps(a.info, sort_keys=True) == json.dumps(b.info, sort_keys=True)
    assert [o.to_json() for o in a.objects] == [o.to_json() for o in b.objects]
    c = make_room(np.random.default_rng(124), "s")
    assert json.dumps(c.info, sort_keys=True) != json.dumps(a.info, sort_keys=True)


def test_info_is_json_and_objects_are_indexed_by_instance_id(rooms):
    for r in rooms:
        json.loads(json.dumps(r.info))
        json.loads(json.dumps([o.to_json() for o in r.objects]))
        assert [o.instance_id for o in r.objects] == list(range(len(r.objects)))
        assert r.wall_height > CEILING_CUT


def test_every_category_appears_and_rooms_vary(rooms):
    labels = {o.label for r in rooms for o in r.objects}
    assert labels == set(CATEGORIES)
    assert {r.info["shape"] for r in rooms} == {"rectangle", "L"}
    sizes = np.array([[r.info["width"], r.info["depth"]] for r in rooms])
    assert sizes.min() >= 4.0 and sizes.max() <= 9.0 and np.ptp(sizes) > 2.0


def test_heights_vary_between_instances(rooms):
    seats = [a["height"] for r in rooms for _, k, a in _all_affordances(r) if k == "seat"]
    beds = [a["height"] for r in rooms for _, k, a in _all_affordances(r) if k == "lie"]
    steps = [a["height"] for r in rooms for _, k, a in _all_affordances(r) if k == "step"]
    assert 0.38 <= min(seats) and max(seats) <= 0.55 and np.std(seats) > 0.02
    assert 0.40 <= min(beds) and max(beds) <= 0.65 and np.std(beds) > 0.03
    assert 0.10 <= min(steps) and max(steps) <= 0.30 and len(set(steps)) >= 3


def test_polygon_orientation_and_floor_faces_up(rooms, meshes):
    for r, m in zip(rooms, meshes):
        assert signed_area_xz(r.floor_polygon) < 0   # counter-clockwise seen from above
        floor = r.mesh.face_instance == -1
        normals = m.face_normals[floor]
        up = normals[:, 1] > 0.99
        # Floor triangles (the first ones) face up; wall faces are the rest of instance -1.
        n_floor = len(triangulate_polygon(r.floor_polygon))
        assert up[:n_floor].all()
        assert np.isclose(m.area_faces[:n_floor].sum(), abs(signed_area_xz(r.floor_polygon)))


def test_no_two_boxes_overlap(rooms):
    tol = 1e-6
    for r in rooms:
        for a, b in itertools.combinations(r.boxes, 2):
            if a.top <= b.bottom + tol or b.top <= a.bottom + tol:
                continue
            assert not rects_overlap(a.footprint(), b.footprint(), eps=tol), (r.scene_id, a, b)


def test_no_box_contains_points_of_another(rooms):
    # Independent of the separating-axis test: points sampled inside each box lie outside all others.
    rng = np.random.default_rng(2)
    for r in rooms[:3]:
        for k, b in enumerate(r.boxes):
            local = rng.uniform(-1, 1, size=(200, 3)) * b.half_size * 0.999
            pts = b.center + local @ b.rotation.T
            others = r.boxes[:k] + r.boxes[k + 1:]
            assert _reference_sdf(pts, others).min() >= -1e-9, (r.scene_id, b)


def test_helpers_for_the_motion_generator(rooms):
    r = rooms[0]
    doc = json.loads(json.dumps(r.scene_json()))
    assert doc["id"] == r.scene_id and len(doc["objects"]) == len(r.objects)
    rng = np.random.default_rng(0)
    spots = np.array([r.random_free_spot(rng) for _ in range(20)])
    assert r.free.is_free(spots).all()
    assert {o.label for o in r.objects_with("seat")} <= {"sofa", "armchair", "chair", "stool"}


def test_pieces_keep_a_walkway_between_them(rooms):
    for r in rooms:
        pieces = {}
        for b in r.boxes:
            if b.instance_id >= 0:
                pieces.setdefault(b.instance_id, []).append(b)
        for i, j in itertools.combinations(pieces, 2):
            # Distance between footprints: probe corners of one against the other's boxes and back.
            pi = np.concatenate([b.footprint() for b in pieces[i]])
            pj = np.concatenate([b.footprint() for b in pieces[j]])
            di = min(b.sdf(np.insert(pj, 1, b.center[1], axis=1)).min() for b in pieces[i])
            dj = min(b.sdf(np.insert(pi, 1, b.center[1], axis=1)).min() for b in pieces[j])
            assert min(di, dj) >= 0.6 - 1e-6, (r.scene_id, i, j)


def test_sdf_matches_brute_force_reference(rooms):
    rng = np.random.default_rng(0)
    for r in rooms[:4]:
        lo, hi = r.floor_polygon.min(0) - 0.5, r.floor_polygon.max(0) + 0.5
        pts = np.stack([rng.uniform(lo[0], hi[0], 3000), rng.uniform(-0.3, 3.0, 3000),
                        rng.uniform(lo[1], hi[1], 3000)], axis=1)
        # Points on furniture surfaces and inside them, where sign errors would show.
        near = np.concatenate([b.corners() for b in r.boxes]) * 0.98 + 0.02 * np.concatenate(
            [np.repeat(b.center[None], 8, 0) for b in r.boxes])
        pts = np.concatenate([pts, near])
        np.testing.assert_allclose(r.sdf(pts), _reference_sdf(pts, r.boxes), atol=1e-9)
        assert (r.sdf(near) < 0).all()


def test_walls_close_the_room(rooms):
    for r in rooms:
        poly = r.floor_polygon
        for k in range(len(poly)):
            p, q = poly[k], poly[(k + 1) % len(poly)]
            t = np.linspace(0.005, 0.995, 50)[:, None]  # the corners themselves are probed below
            edge = p + t * (q - p)
            e = (q - p) / np.linalg.norm(q - p)
            n = np.array([-e[1], e[0]])
            mid_in = points_in_polygon((0.5 * (p + q) + 1e-3 * n)[None], poly)[0]
            out = edge - (n if mid_in else -n) * 0.05
            assert (r.sdf(np.insert(out, 1, 1.0, axis=1)) < 0).all(), r.scene_id
        # Just beyond every corner, diagonally, is wall too (closed corners).
        centre = poly.mean(0)
        for v in poly:
            d = v - centre
            probe = v + 0.05 * np.sign(d)
            if not points_in_polygon(probe[None], poly)[0]:
                assert r.sdf(np.array([[probe[0], 1.0, probe[1]]]))[0] < 0


def test_free_grid_matches_the_geometry(rooms):
    for r in rooms[:3]:
        g = r.free
        assert isinstance(g, FreeSpaceGrid)
        ij = np.argwhere(g.free)
        xz = g.to_world(ij)
        assert points_in_polygon(xz, r.floor_polygon).all()
        for y in (0.02, 0.5, 1.0, 1.7):
            d = r.sdf(np.insert(xz, 1, y, axis=1))
            assert d.min() >= g.clearance - 1e-9
        i, j = g.to_cell(xz)
        np.testing.assert_array_equal(np.stack([i, j], 1), ij)
        assert g.is_free(xz).all()
        # Blocked cells inside the room are within the clearance of a solid seen from above.
        blocked = g.to_world(np.argwhere(~g.free))
        blocked = blocked[points_in_polygon(blocked, r.floor_polygon)]
        blocked = blocked[::5]
        d2 = np.min([_reference_sdf(np.stack([blocked[:, 0], np.full(len(blocked), b.center[1]), blocked[:, 1]], 1), [b])
                     for b in r.boxes], axis=0)
        assert (d2 < g.clearance + 1e-9).all()
        assert not g.is_free(np.array([[1e3, 1e3], [-1e3, 0.0]])).any()
        main = g.main_component()
        assert main.sum() >= 0.95 * g.free.sum()


def test_front_spots_are_free_and_reachable(rooms):
    for r in rooms:
        main = r.free.main_component()
        for o, kind, a in _all_affordances(r):
            f = np.array([a["front"]])
            assert r.free.is_free(f)[0], (r.scene_id, o.name, kind)
            i, j = r.free.to_cell(f)
            assert main[i[0], j[0]], (r.scene_id, o.name, kind)
            c = np.array(a["center"])
            dist = np.linalg.norm(f[0] - c)
            assert 0.3 < dist < 2.0
            if kind in ("seat", "step"):
                # The front spot lies behind the facing (seat) or before the approach (step) direction.
                fwd = np.array([np.sin(a["yaw"]), np.cos(a["yaw"])])
                sign = 1.0 if kind == "seat" else -1.0
                assert sign * np.dot(f[0] - c, fwd) > 0.3 * dist


def test_affordance_heights_match_ray_casts(rooms, meshes):
    n = 0
    for r, m in zip(rooms, meshes):
        for o, kind, a in _all_affordances(r):
            spots = [a["center"]] + list(a.get("places", []))
            xz = np.array(spots, float)
            hit = _ray_heights(m, xz, 3.0)
            np.testing.assert_allclose(hit, a["height"], atol=1e-4, err_msg=f"{r.scene_id} {o.name}")
            np.testing.assert_allclose(r.surface_height(xz), a["height"], atol=1e-9)
            inst = m.ray.intersects_first(np.insert(xz, 1, 3.0, axis=1), np.tile([0.0, -1.0, 0.0], (len(xz), 1)))
            assert (r.mesh.face_instance[inst] == o.instance_id).all()
            lo, hi = np.array(o.bbox_min), np.array(o.bbox_max)
            assert (xz >= lo[[0, 2]]).all() and (xz <= hi[[0, 2]]).all()
            n += len(spots)
    assert n > 30


def test_surface_height_matches_rays_from_the_ceiling_cut(rooms, meshes):
    rng = np.random.default_rng(1)
    for r, m in zip(rooms[:5], meshes[:5]):
        lo, hi = r.floor_polygon.min(0), r.floor_polygon.max(0)
        xz = rng.uniform(lo, hi, size=(3000, 2))
        xz = xz[points_in_polygon(xz, r.floor_polygon)]
        np.testing.assert_allclose(r.surface_height(xz), _ray_heights(m, xz, CEILING_CUT), atol=1e-4)
        assert (r.surface_height(r.free.to_world(np.argwhere(r.free.free))) == 0).all()


def test_names_are_unique_and_say_colour_and_category(rooms):
    for r in rooms:
        names = [o.name for o in r.objects]
        assert len(set(names)) == len(names), r.scene_id
        for o in r.objects:
            hue = CATEGORY_HUES[o.label][0]
            assert o.name.endswith(f"{hue} {o.label}")
            assert all(0 <= c <= 1 for c in o.color)
        colours = [o.color for o in r.objects]
        assert len(set(colours)) == len(colours)
        assert r.info["floor_color"] != r.info["wall_color"]


def test_mesh_is_valid_and_open_at_the_top(rooms, meshes):
    for r, m in zip(rooms, meshes):
        v, f, fi = r.mesh.vertices, r.mesh.faces, r.mesh.face_instance
        assert v.dtype == np.float32 and f.dtype == np.int32 and fi.dtype == np.int32
        assert np.isfinite(v).all() and f.min() >= 0 and f.max() < len(v)
        assert fi.shape == (len(f),)
        assert set(np.unique(fi)) == {-1} | {o.instance_id for o in r.objects}
        assert (m.area_faces > 1e-8).all()
        assert v[:, 1].min() >= 0.0 and np.isclose(v[:, 1].max(), r.wall_height)
        for o in r.objects:
            vo = v[np.unique(f[fi == o.instance_id])]
            np.testing.assert_allclose(vo.min(0), o.bbox_min, atol=1e-5)
            np.testing.assert_allclose(vo.max(0), o.bbox_max, atol=1e-5)
        # Every box is closed and wound outwards: the mesh's furniture volume equals the boxes'.
        vol = sum(float(np.prod(2 * b.half_size)) for b in r.boxes)
        assert np.isclose(m.volume, vol, rtol=1e-4)
        # No ceiling: a ray from high above a free cell reaches the floor.
        free_xz = r.free.to_world(np.argwhere(r.free.free)[::97])
        np.testing.assert_allclose(_ray_heights(m, free_xz, 10.0), 0.0, atol=1e-6)


def test_bad_generator_is_a_clear_error():
    with pytest.raises(ScemosError, match="numpy Generator"):
        make_room(42, "scene_000")  # type: ignore[arg-type]


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_box_sdf_matches_reference_for_random_boxes(seed):
    rng = np.random.default_rng(seed)
    box = Box(rng.uniform(-2, 2, 3), rng.uniform(0.02, 1.5, 3), rng.uniform(-np.pi, np.pi), 0)
    pts = np.concatenate([rng.uniform(-4, 4, (64, 3)), box.center + rng.uniform(-1, 1, (64, 3)) * box.half_size])
    np.testing.assert_allclose(box.sdf(pts), _reference_sdf(pts, [box]), atol=1e-12)
    # Corners lie on the surface; the centre is inside by the smallest half size.
    np.testing.assert_allclose(box.sdf(box.corners()), 0.0, atol=1e-12)
    assert np.isclose(box.sdf(box.center[None])[0], -box.half_size.min())


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_rect_overlap_agrees_with_point_sampling(seed):
    rng = np.random.default_rng(seed)
    a = rect_quad(rng.uniform(-1, 1, 2), rng.uniform(0.1, 1.0, 2), rng.uniform(-np.pi, np.pi))
    b = rect_quad(rng.uniform(-1, 1, 2), rng.uniform(0.1, 1.0, 2), rng.uniform(-np.pi, np.pi))
    # Dense points of a (its interior and boundary) inside b mean overlap; SAT must then agree.
    w = rng.dirichlet(np.ones(4), size=4000)
    pts = w @ a
    hit = points_in_polygon(pts, b).any()
    if hit:
        assert rects_overlap(a, b)
    if not rects_overlap(a, b):
        assert not hit
    assert rects_overlap(a, a)
