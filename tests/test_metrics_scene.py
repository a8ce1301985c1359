"""Scene metrics on analytic cases: penetration depth into a box, contact, goal reach."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import REST_POSE, box_triangles
from scemos_jax.body.capsules import capsule_points
from scemos_jax.data import SceneMesh
from scemos_jax.evaluate import metrics
from scemos_jax.evaluate.interaction import interaction_frames, object_mesh, rectangle_distance
from scemos_jax.evaluate.scene_sdf import VoxelSDF, signed_distance

BOX_LO, BOX_HI = (0.2, 0.0, 0.2), (1.4, 0.5, 1.4)  # a 0.5 m high block on a 1.6 m square floor
VOXEL = 0.02


def _scene() -> SceneMesh:
    floor_v = np.array([[0, 0, 0], [1.6, 0, 0], [1.6, 0, 1.6], [0, 0, 1.6]], float)
    floor_f = np.array([[0, 2, 1], [0, 3, 2]])
    bv, bf = box_triangles(BOX_LO, BOX_HI)
    return SceneMesh(np.concatenate([floor_v, bv]).astype(np.float32), np.concatenate([floor_f, bf + 4]).astype(np.int32),
                     np.array([-1, -1] + [0] * 12, np.int32))


@pytest.fixture(scope="session")
def scene_sdf():
    mesh = _scene()
    return mesh, VoxelSDF(mesh, voxel=VOXEL, margin=0.1, y_range=(-0.2, 2.0))


def _body_at(x, z, lowest_y):
    """REST_POSE moved so that its lowest capsule surface point is at height lowest_y."""
    pts, radii = capsule_points(REST_POSE)
    drop = (pts[:, 1] - radii).min()
    return REST_POSE + np.array([x - REST_POSE[0, 0], lowest_y - drop, z - REST_POSE[0, 2]])


@pytest.mark.parametrize("depth", [0.0, 0.04, 0.10])
def test_foot_pushed_into_box_gives_its_depth(scene_sdf, depth):
    _, sdf = scene_sdf
    body = _body_at(0.8, 0.8, BOX_HI[1] - depth)[None]
    _, pen_max = metrics.penetration_cm(body, [sdf])
    assert abs(pen_max / 100 - depth) <= VOXEL  # within one voxel


def test_body_in_the_air_has_no_penetration(scene_sdf):
    _, sdf = scene_sdf
    body = np.stack([_body_at(0.8, 0.8, 0.6), _body_at(0.8, 0.8, BOX_HI[1] - 0.06)])
    mean, peak = metrics.penetration_cm(body, [sdf])
    assert mean == pytest.approx(peak / 2, abs=0.5)  # one frame free, one 6 cm deep: the mean runs over frames
    assert 5.0 <= peak <= 7.0


def test_signed_distance_of_a_slab():
    occ = np.zeros((1, 10, 1), bool)
    occ[0, :4] = True  # solid up to the boundary between cells 3 and 4
    sdf = signed_distance(occ, 0.1)[0, :, 0]
    np.testing.assert_allclose(sdf, (np.arange(10) + 0.5) * 0.1 - 0.4, atol=1e-6)


def _sitting(frames=10, x=0.8, z=0.8):
    """A body lowered onto the block top (seat height 0.5), held still: the 'sit' posture."""
    body = REST_POSE + np.array([x - REST_POSE[0, 0], BOX_HI[1] + 0.08 - REST_POSE[0, 1], z - REST_POSE[0, 2]])
    return np.repeat(body[None], frames, axis=0)


def test_contact_on_target_and_off_it(scene_sdf):
    mesh, _ = scene_sdf
    case = {"action": "sit", "height": BOX_HI[1], "object": object_mesh(mesh, 0)}
    on, n_on = metrics.contact([_sitting()], 10.0, [case])
    assert n_on == 10 and on == 1.0
    off, n_off = metrics.contact([_sitting(x=3.0, z=3.0)], 10.0, [case])  # sitting in the air, 1.6 m away
    assert n_off == 10 and off == 0.0
    none, n_none = metrics.contact([np.repeat(_body_at(0.8, 0.8, 0.0)[None], 5, 0)], 10.0, [case])
    assert none is None and n_none == 0  # standing: no interaction frame at all


def test_interaction_frames_need_a_slow_pelvis():
    walk = _sitting(frames=6)
    walk[:, :, 0] += np.arange(6)[:, None] * 0.1  # 1 m/s at 10 fps
    assert not interaction_frames(walk, 10.0, "sit", BOX_HI[1]).any()


def test_goal_reach_needs_place_and_posture():
    spec = {"action": "sit", "height": BOX_HI[1], "center": [0.8, 0.8], "size": [0.6, 0.6], "yaw": 0.0}
    standing = np.repeat(_body_at(0.8, 0.8, 0.0)[None], 3, 0)
    value, n = metrics.goal_reach([_sitting(), standing, _sitting(x=2.5, z=0.8), _sitting()], [spec, spec, spec, None])
    assert n == 3 and value == pytest.approx(1 / 3)


def test_rectangle_distance_is_rotation_aware():
    d = rectangle_distance(np.array([[0.0, 2.0], [2.0, 0.0]]), [0, 0], [2.0, 0.5], np.pi / 2)
    # yaw π/2: the 'along' axis (0.5 m) is +x, the 'across' axis (2 m) is z
    np.testing.assert_allclose(d, [1.0, 1.75])
