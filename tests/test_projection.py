"""The scene projection (generate/projection.py): per-frame root offsets that take the capsule body
out of the solids it is in, checked against the evaluation's 2 cm field on a floor with one box."""

from __future__ import annotations

import pathlib
import sys

import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import trimesh  # noqa: E402
from conftest import REST_POSE  # noqa: E402

from scemos_jax.body.capsules import capsule_points, penetration_depth  # noqa: E402
from scemos_jax.generate import projection  # noqa: E402
from scemos_jax import skeleton  # noqa: E402
from scemos_jax.scene.sdf import VoxelSDF  # noqa: E402

BOX = (2.0, 2.0, 0.5, 0.5)  # centre x, z, half-size, height: x and z in [1.5, 2.5], top at 0.5


def floor(size: float, boxes=()) -> trimesh.Trimesh:
    """A floor slab [0, size]² 0.3 m thick under y = 0 (as the procedural rooms have) plus boxes
    (centre x, z, half-size, height)."""
    parts = [trimesh.creation.box((size, 0.3, size), trimesh.transformations.translation_matrix((size / 2, -0.15, size / 2)))]
    for cx, cz, half, h in boxes:
        parts.append(trimesh.creation.box((2 * half, h, 2 * half), trimesh.transformations.translation_matrix((cx, h / 2, cz))))
    return trimesh.util.concatenate(parts)


@pytest.fixture(scope="module")
def room():
    mesh = floor(size=4.0, boxes=[BOX])
    return projection.scene_field(mesh), VoxelSDF(mesh, voxel=0.02)


def _body(x, z, lowest_y, frames=1):
    """REST_POSE (x, z) at its pelvis, its lowest capsule surface point at lowest_y, repeated."""
    pts, radii = capsule_points(REST_POSE)
    drop = (pts[:, 1] - radii).min()
    one = REST_POSE + np.array([x - REST_POSE[0, 0], lowest_y - drop, z - REST_POSE[0, 2]])
    return np.repeat(one[None], frames, axis=0)


def test_a_body_sunk_into_the_floor_is_lifted_out_of_it(room):
    field, metric = room
    body = _body(0.8, 0.8, -0.10, frames=5)
    shift = projection.root_offsets(body, field)
    assert penetration_depth(body, metric).min() > 0.09
    assert penetration_depth(body + shift[:, None], metric).max() < 0.03
    np.testing.assert_allclose(shift[:, 1], 0.10, atol=0.03)  # straight up, by the depth
    assert np.abs(shift[:, [0, 2]]).max() < 0.02


def test_a_body_clear_of_the_scene_is_not_moved(room):
    field, _ = room
    np.testing.assert_array_equal(projection.root_offsets(_body(0.8, 0.8, 0.01, frames=3), field), 0.0)


def test_legs_in_the_side_of_a_box_are_pushed_out_sideways_not_lifted_onto_it(room):
    field, metric = room
    body = _body(1.5, 0.8 + 1.2, 0.0)  # pelvis over the box's x = 1.5 face, legs 0.1 m inside it
    shift = projection.root_offsets(body, field)
    assert penetration_depth(body, metric).max() > 0.05
    assert penetration_depth(body + shift[:, None], metric).max() < 0.03
    assert shift[0, 0] < -0.05 and abs(shift[0, 1]) < 0.03  # out through the face it is nearest


def test_offsets_are_capped_and_smooth_over_time(room, monkeypatch):
    field, _ = room
    monkeypatch.setattr(projection, "MAX_SHIFT", 0.1)
    body = np.concatenate([_body(0.8, 0.8, 0.0, 10), _body(0.8, 0.8, -0.2, 1), _body(0.8, 0.8, 0.0, 10)])
    shift = projection.root_offsets(body, field)
    assert np.linalg.norm(shift, axis=1).max() <= 0.1 + 1e-9
    assert shift[10, 1] == pytest.approx(0.1, abs=1e-6)  # deeper than the cap: only the cap
    assert 0 < shift[9, 1] < shift[10, 1]  # its neighbours ease in and out


def test_the_field_is_built_once_per_mesh_content():
    a, b = floor(size=3.0, boxes=[BOX]), floor(size=3.0, boxes=[BOX])
    assert projection.scene_field(a) is projection.scene_field(b)
    assert projection.scene_field(floor(size=3.5)) is not projection.scene_field(a)


@pytest.fixture(scope="module")
def walled():
    """The 4 m floor with a 0.1 m wall 2.5 m tall along its x = 4 edge (x in [3.9, 4.0])."""
    wall = trimesh.creation.box((0.1, 2.5, 4.0), trimesh.transformations.translation_matrix((3.95, 1.25, 2.0)))
    mesh = trimesh.util.concatenate([floor(size=4.0), wall])
    return mesh, projection.scene_field(mesh), VoxelSDF(mesh, voxel=0.02)


def test_the_field_is_closed_beyond_the_walls(walled):
    mesh, field, _ = walled
    open_field = VoxelSDF(mesh, voxel=projection.VOXEL, y_range=projection.Y_RANGE)
    beyond, inside = np.array([[4.15, 1.0, 2.0]]), np.array([[2.0, 1.0, 2.0]])
    assert open_field(beyond)[0] > 0.05 and field(beyond)[0] < -0.05  # free in the open field, solid when closed
    assert field(inside)[0] == pytest.approx(open_field(inside)[0])  # the room itself is unchanged


def test_a_body_that_went_through_a_wall_is_pushed_back_into_the_room(walled):
    _, field, metric = walled
    body = _body(3.95, 2.0, 0.0)  # pelvis inside the wall: half the body on each side of it
    shift = projection.root_offsets(body, field)
    assert penetration_depth(body, metric).max() > 0.05
    assert penetration_depth(body + shift[:, None], metric).max() < 0.05
    assert shift[0, 0] < -0.1  # back into the room (x < 3.9), not out through the far face
    beyond = _body(4.15, 2.0, 0.0)  # pelvis 0.15 m beyond the wall, outside the room
    moved = beyond + projection.root_offsets(beyond, field)[:, None]
    assert metric.outside(beyond[:, 0][:, [0, 2]]).all() and not metric.outside(moved[:, 0][:, [0, 2]]).any()


def _seated_body(x, z, ankle_y):
    """REST_POSE with its thighs forward and shins down (a seated pose, pelvis 0.49 m above the
    ankles), moved so that its pelvis is at (x, z) and its ankles at height ankle_y."""
    pose = REST_POSE.copy()
    for hip, knee, ankle, toe in ((1, 4, 7, 10), (2, 5, 8, 11)):
        pose[knee] = pose[hip] + (0.0, 0.0, 0.36)
        pose[ankle] = pose[knee] + (0.0, -0.40, 0.0)
        pose[toe] = pose[ankle] + (0.01, -0.06, 0.13)
    return (pose + np.array([x - pose[0, 0], ankle_y - pose[7, 1], z - pose[0, 2]]))[None]


def _bones(j):
    return np.linalg.norm(j[:, 1:] - j[:, skeleton.PARENTS[1:]], axis=-1)


def test_a_seated_body_with_its_feet_in_the_floor_bends_its_knees_instead_of_rising(room):
    field, metric = room
    body = _seated_body(0.8, 0.8, ankle_y=-0.02)  # the feet about 0.1 m into the floor, nothing else in a solid
    assert projection.seated(body).all() and not projection.seated(_body(0.8, 0.8, 0.0)).any()
    np.testing.assert_array_equal(projection.root_offsets(body, field), 0.0)  # not lifted for its feet
    moved = body + projection.project(body, field)
    assert penetration_depth(body, metric).max() > 0.08
    assert penetration_depth(moved, metric).max() < 0.03
    legs = [4, 5, 7, 8, 10, 11]  # knees, ankles, toes
    np.testing.assert_array_equal(np.delete(moved, legs, axis=1), np.delete(body, legs, axis=1))
    np.testing.assert_allclose(_bones(moved), _bones(body), atol=1e-9)  # rigid bones
    assert (moved[0, [7, 8], 1] > body[0, [7, 8], 1] + 0.05).all()  # the ankles came up


def test_a_floor_thinner_than_a_voxel_keeps_the_closed_room_open():
    # a 2 cm floor holds no 4 cm voxel centre, but its surface is still there: the room stays free
    thin = trimesh.creation.box((4.0, 0.02, 4.0), trimesh.transformations.translation_matrix((2.0, -0.01, 2.0)))
    field = projection.scene_field(thin)
    assert field(np.array([[2.0, 0.5, 2.0]]))[0] > 0.3
    body = _body(2.0, 2.0, 0.01)
    np.testing.assert_array_equal(projection.project(body, field), 0.0)


def _facing_away(body, z_pelvis):
    """The seated body mirrored in z about its pelvis: thighs toward -z."""
    out = body.copy()
    out[..., 2] = 2 * z_pelvis - out[..., 2]
    return out


def test_the_field_reads_the_surface_below_a_point(room):
    field, _ = room
    top = field.surface_below(np.array([[2.0, 0.8, 2.0], [0.8, 0.8, 0.8], [2.0, 0.3, 2.0], [50.0, 0.5, 50.0]]))
    np.testing.assert_allclose(top[:2], [0.5, 0.0], atol=field.voxel / 2 + 1e-9)  # the box's top, the floor
    assert abs(top[2] - 0.3) <= field.voxel / 2 + 1e-9  # inside the box: the top of the point's own voxel
    assert top[3] == -np.inf  # off the grid


def test_a_body_sitting_down_short_of_a_seat_slides_onto_it_and_one_on_it_stays(room):
    field, _ = room
    # the box's edge at z = 1.5 (top 0.5): a seated pelvis 0.25 m in front of it, 0.57 m over the floor
    short = _facing_away(_seated_body(2.0, 1.25, ankle_y=0.08), 1.25)
    standing = _body(2.0, 0.9, 0.0)
    motion = np.concatenate([np.repeat(standing, 8, axis=0), np.repeat(short, 12, axis=0)])
    offsets = projection.seat_offsets(motion, field)
    assert (offsets[:, 1] == 0).all() and np.abs(offsets[:, 0]).max() < 1e-9
    seated_z = offsets[8:, 2]
    np.testing.assert_allclose(seated_z, seated_z[0])  # one offset for the stretch
    assert 0.25 + projection.SEAT_MARGIN - 0.01 <= seated_z[0] <= 0.25 + projection.SEAT_MARGIN + field.voxel + 0.01
    ramp = offsets[8 - projection.SEAT_RAMP:8, 2]
    assert (np.diff(ramp) > 0).all() and 0 < ramp[0] < ramp[-1] < seated_z[0]  # faded in
    np.testing.assert_array_equal(offsets[:8 - projection.SEAT_RAMP], 0.0)
    moved = motion + projection.project(motion, field)
    assert 1.5 + projection.SEAT_MARGIN - 0.01 <= moved[-1, skeleton.PELVIS, 2] <= 2.5  # over the seat
    assert 0.5 <= moved[-1, skeleton.PELVIS, 1] <= 0.8
    on_seat = _facing_away(_seated_body(2.0, 1.8, ankle_y=0.08), 1.8)  # pelvis 0.07 m over the top
    np.testing.assert_array_equal(projection.seat_offsets(np.repeat(on_seat, 5, axis=0), field), 0.0)
    on_floor = _seated_body(0.6, 0.6, ankle_y=0.08)  # nothing at seat height within reach
    np.testing.assert_array_equal(projection.seat_offsets(np.repeat(on_floor, 5, axis=0), field), 0.0)
