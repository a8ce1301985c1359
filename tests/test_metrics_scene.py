"""Scene metrics on analytic cases: penetration depth into a box, contact, goal reach."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import REST_POSE, box_scene, box_triangles
from scemos_jax.body.capsules import capsule_points
from scemos_jax.dataset import SceneMesh
from scemos_jax.evaluate import metrics
from scemos_jax.evaluate.interaction import interaction_frames, object_mesh, rectangle_distance
from scemos_jax.scene.sdf import VoxelSDF, signed_distance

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


# --- the strict on-target rule ---------------------------------------------------------------------

def _seat_spec(mesh, action="sit"):
    return {"action": action, "height": BOX_HI[1], "center": [0.8, 0.8], "size": [0.6, 0.6], "yaw": 0.0,
            "object": object_mesh(mesh, 0)}


def _pelvis_at(x, y, z, pose=REST_POSE):
    return pose + np.array([x - pose[0, 0], y - pose[0, 1], z - pose[0, 2]])


def test_on_target_sit_needs_the_seat_the_height_and_touch(scene_sdf):
    mesh, _ = scene_sdf
    spec = _seat_spec(mesh)
    assert metrics.on_target_ok(_sitting(), spec)  # pelvis 8 cm above the seat, over it, touching
    # sitting on the floor 0.2 m beside the block: the old goal rule passes it, the strict one does not
    floor = np.repeat(_pelvis_at(1.6, 0.15, 0.8)[None], 3, 0)
    goal = {k: spec[k] for k in ("action", "height", "center", "size", "yaw")}
    assert metrics.goal_reach([floor], [goal])[0] == 1.0
    assert not metrics.on_target_ok(floor, spec)
    assert not metrics.on_target_ok(np.repeat(_pelvis_at(0.8, BOX_HI[1] + 0.93, 0.8)[None], 3, 0), spec)  # standing on it
    far_object = dict(spec, object=object_mesh(mesh, -1))  # the floor slab is 0.5 m below: no touch
    hovering = np.repeat(_pelvis_at(0.8, BOX_HI[1] + 0.25, 0.8, REST_POSE * [1, 0.2, 1])[None], 3, 0)
    assert metrics.on_target_ok(hovering, spec) and not metrics.on_target_ok(hovering, far_object)


def test_on_target_lie_needs_a_horizontal_trunk(scene_sdf):
    mesh, _ = scene_sdf
    spec = dict(_seat_spec(mesh, "lie"), size=[1.0, 1.0])
    flat = REST_POSE @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]]).T  # rotated 90° about x: y -> z
    lying = np.repeat(_pelvis_at(0.8, BOX_HI[1] + 0.1, 0.8, flat)[None], 3, 0)
    assert metrics.on_target_ok(lying, spec)
    assert not metrics.on_target_ok(_sitting(frames=3), spec)  # upright trunk: 90° from horizontal


def test_on_target_step_up_needs_both_feet_on_top(scene_sdf):
    mesh, _ = scene_sdf
    spec = _seat_spec(mesh, "step_up")
    on_top = np.repeat(_body_at(0.8, 0.8, BOX_HI[1])[None], 3, 0)  # soles on the block's top
    assert metrics.on_target_ok(on_top, spec)
    one_off = on_top.copy()
    one_off[-1, 8, 0] += 0.5  # the right ankle at x 1.21, past the top rectangle's edge at x 1.1
    assert not metrics.on_target_ok(one_off, spec)
    assert not metrics.on_target_ok(np.repeat(_body_at(0.8, 0.8, 0.0)[None], 3, 0), spec)  # feet inside it


def test_stand_up_and_step_down_count_only_with_the_posture_change(scene_sdf):
    mesh, _ = scene_sdf
    standing = _body_at(2.5, 0.8, 0.0)
    stand_up = np.stack([_sitting(frames=1)[0], standing])
    assert metrics.on_target_ok(stand_up, _seat_spec(mesh, "stand_up"))
    assert not metrics.on_target_ok(np.stack([standing, standing]), _seat_spec(mesh, "stand_up"))  # stood all along
    on_top = _body_at(0.8, 0.8, BOX_HI[1])
    step_down = _seat_spec(mesh, "step_down")
    assert metrics.on_target_ok(np.stack([on_top, standing]), step_down)
    assert not metrics.on_target_ok(np.stack([on_top, on_top]), step_down)  # never left the step
    assert not metrics.on_target_ok(np.stack([standing, standing]), step_down)  # was never on it
    value, counted = metrics.on_target([np.stack([on_top, standing]), stand_up, stand_up],
                                       [step_down, None, _seat_spec(mesh, "stand_up")])
    assert counted == 2 and value == 1.0


# --- collisions --------------------------------------------------------------------------------------

@pytest.fixture(scope="session")
def room_sdf():
    """box_scene: a 5 x 4 m room, 0.1 m walls, a 0.75 m table at x 3.2-4.2, z 1.5-2.3."""
    mesh, _, _ = box_scene()
    return VoxelSDF(mesh, voxel=0.05, margin=0.3)


def test_collision_counts_walls_solids_and_outside_the_room(room_sdf):
    free = _body_at(2.0, 1.0, 0.0)         # standing on the floor: 0 cm deep
    in_table = _body_at(3.7, 1.9, 0.0)     # legs through the table top
    in_wall = _body_at(5.05, 2.0, 0.0)     # the pelvis inside the 0.1 m wall at x 5.0-5.1
    beyond = _body_at(5.3, 2.0, 0.0)       # past the wall, in the margin: no floor under it
    off_grid = _body_at(8.0, 2.0, 0.0)
    frames = np.stack([free, in_table, in_wall, beyond, off_grid])
    np.testing.assert_array_equal(metrics.colliding_frames(frames, room_sdf), [False, True, True, True, True])
    walk = np.stack([free] * 6 + [in_table] * 2)  # pooled over every frame of every motion: 2 of 9
    assert metrics.collision_share([walk, free[None]], [room_sdf, room_sdf]) == pytest.approx(2 / 9)


def test_outside_the_room_is_where_no_floor_is(room_sdf):
    xz = np.array([[0.05, 0.05], [4.95, 3.95], [-0.2, 2.0], [2.0, 4.3], [20.0, 0.0]])
    np.testing.assert_array_equal(room_sdf.outside(xz), [False, False, True, True, True])


def test_case_scores_pool_to_the_table_metrics(scene_sdf):
    from scemos_jax.evaluate.case_scores import pooled, score_case

    mesh, sdf = scene_sdf
    touch = {"action": "sit", "height": BOX_HI[1], "object": object_mesh(mesh, 0)}
    goal = {k: v for k, v in _seat_spec(mesh).items() if k != "object"}
    motions = [_sitting(), _sitting(x=3.0, z=3.0)]
    scores = [score_case(m, 10.0, {"goal": goal, "contact": touch, "on_target": _seat_spec(mesh)}, sdf)
              for m in motions]
    row, counts = pooled(scores)
    assert (row["contact"], counts["interaction_frames"]) == metrics.contact(motions, 10.0, [touch, touch])
    assert row["goal_reach"] == metrics.goal_reach(motions, [goal, goal])[0] == 0.5
    assert row["on_target"] == metrics.on_target(motions, [_seat_spec(mesh)] * 2)[0] == 0.5
    assert row["penetration_mean_cm"] == pytest.approx(metrics.penetration_cm(motions, [sdf, sdf])[0])
    assert row["collision_share"] == pytest.approx(metrics.collision_share(motions, [sdf, sdf]))
