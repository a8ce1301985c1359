"""Properties of the procedural motions: exact bones, planted feet, no penetration, seat contact,
seat height changes the pose, a person's gait, blended turns, bad sequences rejected, determinism."""

import numpy as np
import pytest

from scemos_jax.body.capsules import CAPSULES, capsule_points, penetration_depth
from scemos_jax.sources.procedural import actions as act
from scemos_jax.sources.procedural.character import make_character
from scemos_jax.sources.procedural.checks import (
    MAX_BONE_DRIFT, MAX_FOOT_SLIDE, bone_drift, check_sequence, foot_contacts, foot_slide)
from scemos_jax.sources.procedural.gait import MIN_WALK_DISTANCE, RANGES, gait_figures, gait_problems, strides
from scemos_jax.sources.procedural.locomotion import SWING_FRAC, animate_steps, feet_of
from scemos_jax.kinematics import two_bone_ik
from scemos_jax.sources.procedural.motion_rig import pose_joints, standing_params
from scemos_jax.sources.procedural.paths import BLEND_TURN, MAX_STEP_TURN, path_steps, plan_path
from scemos_jax.dataset.types import Annotation
from scemos_jax.sources.procedural.motion_sdf import CulledSdf
from scemos_jax.sources.procedural.room import make_room
from scemos_jax.sources.procedural.room_box import Box
from scemos_jax.sources.procedural.sequences import Rejected, make_sequence

FPS = 30.0


@pytest.fixture(scope="session")
def generated():
    """A few accepted sequences from two rooms (rejections retried with the same rng)."""
    out = []
    for scene in range(2):
        room = make_room(np.random.default_rng(100 + scene), f"scene_{scene}")
        for k in range(2):
            rng = np.random.default_rng([scene, k])
            for _ in range(8):
                try:
                    out.append((room, make_sequence(room, rng, max_seconds=20.0)))
                    break
                except Rejected:
                    continue
    assert len(out) >= 3
    return out


def _rest(char):
    return np.array([char.ankle_height, char.toe_height] * 2)


def test_generated_sequences_pass_every_rule(generated):
    for room, seq in generated:
        char = make_character(seq.height)
        j = seq.joints.astype(np.float64)
        assert bone_drift(j) < MAX_BONE_DRIFT
        slide = foot_slide(j, FPS, foot_contacts(j, room.surface_height, _rest(char)))
        assert slide < MAX_FOOT_SLIDE
        assert penetration_depth(j, CulledSdf(room.boxes)).max() <= 1e-4   # exact below 0.3 m (tested below)
        assert j[..., 1].min() >= -1e-4
        assert len(seq.annotations) >= 2
        for a in seq.annotations:
            assert 0 <= a.start < a.end <= len(j)


def test_texts_name_the_target(generated):
    for room, seq in generated:
        for a in seq.annotations:
            if a.target is not None and a.action in ("sit", "lie", "step_up"):
                assert room.objects[a.target].name in a.text


def _walk_across(swing_frac=SWING_FRAC, start_yaw=None):
    """A walk across room 3 from its first free cell to its last: (character, path, steps, params, contact)."""
    char = make_character(1.70)
    room = make_room(np.random.default_rng(3), "s")
    free = np.argwhere(room.free.main_component())
    a, b = room.free.to_world(free[0])[0], room.free.to_world(free[-1])[0]
    st = standing_params(char, a, 0.0)
    path = plan_path(room.free, a, b)
    steps = path_steps(char, path, feet_of(char, st), room.surface_height, start_yaw=start_yaw)
    p, contact = animate_steps(char, st, steps, FPS, swing_frac=swing_frac)
    return char, path, steps, p, contact


def test_feet_planted_during_stance_are_still():
    char, _, _, p, contact = _walk_across()
    j = pose_joints(char, p)
    for side, (ankle, toe) in enumerate(((7, 10), (8, 11))):
        planted = contact[1:, side] & contact[:-1, side]
        flat = planted & (p.foot_pitch[1:, side] == 0) & (p.foot_pitch[:-1, side] == 0)
        moved = np.linalg.norm(np.diff(j, axis=0), axis=-1)
        assert moved[planted, toe].max() < 1e-9                  # a stance foot's toe does not move at all,
        assert moved[flat, ankle].max() < 1e-9                   # nor its ankle until the heel lifts
        assert (p.foot_pitch[:, side] < -0.5).any()              # heel-off before a stride
    assert contact.all(axis=1).any() and (~contact).any()


def test_generated_world_walks_like_a_person(generated):
    pooled = {}
    for _, seq in generated:
        figures = gait_figures(seq.joints, FPS, seq.annotations)
        assert gait_problems(figures) == []
        assert all(d >= MIN_WALK_DISTANCE for d in figures["walk_distances"])
        for k, v in strides(seq.joints, FPS).items():
            pooled.setdefault(k, []).extend(v)
    assert len(pooled["speed"]) >= 10                             # the small world does walk
    for k, (lo, hi) in RANGES.items():
        assert lo <= np.mean(pooled[k]) <= hi, k
    # The targets inside the ranges: stance ~60 %, a steady pelvis, a ~0.4 s swing at 4-5 m/s.
    assert 0.58 < np.mean(pooled["stance_share"]) < 0.67
    assert np.mean(pooled["pelvis_variation"]) < 0.13
    assert 0.35 < np.mean(pooled["swing_time"]) < 0.45
    assert 3.0 < np.mean(pooled["peak_foot_speed"]) < 5.0


def test_gait_checks_reject_walks_no_person_makes():
    char, _, _, p, _ = _walk_across()
    good = pose_joints(char, p)
    assert gait_problems(gait_figures(good, FPS)) == []
    _, _, _, p_short, _ = _walk_across(swing_frac=0.5)             # a foot that whips through a short swing
    short = gait_problems(gait_figures(pose_joints(char, p_short), FPS))
    assert any("stance_share" in m for m in short) and any("swing_time" in m for m in short)
    hurried = gait_problems(gait_figures(good[::2], FPS))          # the same walk played twice as fast
    assert any("speed" in m for m in hurried) and any("cadence" in m for m in hurried)
    surging = good.copy()
    t = np.arange(len(good)) / FPS
    surging[:, 0, 0] += 0.06 * np.sin(2 * np.pi * t * 1.8)        # the pelvis surging with every step
    assert any("pelvis_variation" in m for m in gait_problems(gait_figures(surging, FPS)))
    shuffle = [Annotation(0, 20, "walk to the sofa", "walk")]       # labelled a walk, moves a few cm
    assert any("walk annotation" in m for m in gait_problems(gait_figures(good, FPS, shuffle)))


def test_turns_are_blended_into_the_first_steps():
    _, path, plain, _, _ = _walk_across()
    heading = plain[0].yaw
    _, _, steps, p, _ = _walk_across(start_yaw=heading + np.radians(90))
    offsets = np.degrees([s.yaw - q.yaw for s, q in zip(steps, plain)])
    assert abs(offsets[0] - 45) < 1e-6 and np.allclose(offsets[1:], 0, atol=1e-6)   # 45 deg per step
    assert abs(np.degrees(p.yaw[-1] - plain[-1].yaw)) < 1                      # facing the path by the end
    assert np.degrees(BLEND_TURN) >= 90 and np.degrees(MAX_STEP_TURN) == 45


@pytest.mark.parametrize("off_deg, on_the_spot", [(0, False), (90, False), (170, True)])
def test_walks_turn_on_the_spot_only_for_a_target_behind(off_deg, on_the_spot):
    from scemos_jax.sources.procedural.sequences import _Builder
    room = make_room(np.random.default_rng(3), "s")
    free = np.argwhere(room.free.main_component())
    a, goal = room.free.to_world(free[0])[0], room.free.to_world(free[-1])[0]
    path = plan_path(room.free, a, goal)
    d = path[6] - path[0]
    b = _Builder(room, make_character(1.70), np.random.default_rng(0), FPS)
    b.add(standing_params(b.char, a, float(np.arctan2(d[0], d[1])) + np.radians(off_deg)))
    b.walk_to(goal)
    assert len(b.parts) == (3 if on_the_spot else 2)              # [start, (turn,) walk]
    assert b.walked(1, b.n)


def test_seat_height_changes_the_sitting_pose():
    char = make_character(1.70)
    low = act.solve_seat(char, (0.0, 0.0), 0.0, 0.38, 0.6)
    high = act.solve_seat(char, (0.0, 0.0), 0.0, 0.52, 0.6)
    jl, jh = pose_joints(char, low.seated)[0], pose_joints(char, high.seated)[0]
    assert jh[0, 1] - jl[0, 1] > 0.10                              # pelvis follows the seat
    for j, h in ((jl, 0.38), (jh, 0.52)):
        assert abs(j[7, 1] - char.ankle_height) < 1e-9            # feet on the floor
        assert j[0, 1] > h
    knee_angle = lambda j: np.degrees(np.arccos(np.dot(j[1] - j[4], j[7] - j[4]) /
                                                 np.linalg.norm(j[1] - j[4]) / np.linalg.norm(j[7] - j[4])))
    assert knee_angle(jh) - knee_angle(jl) > 10                    # legs straighten on the higher seat


def test_seated_body_rests_on_the_seat_without_penetration():
    char = make_character(1.70)
    height, depth = 0.45, 0.6
    seat_box = Box(center=(0.0, height / 2, 0.0), half_size=(0.3, height / 2, depth / 2), yaw=0.0, instance_id=0)
    for h, d in ((height, depth),):
        seat = act.solve_seat(char, (0.0, 0.0), 0.0, h, d)
        j = pose_joints(char, seat.seated)
        assert penetration_depth(j, seat_box.sdf)[0] == 0.0
        pts, radii = capsule_points(j[0], 5)
        gap = (seat_box.sdf(pts) - radii).min()
        assert 0.0 <= gap < 0.02                                    # contact, not penetration


def test_two_bone_ik_vs_reference():
    rng = np.random.default_rng(0)
    root = rng.normal(size=(50, 3))
    target = root + rng.normal(size=(50, 3)) * 0.4
    pole = rng.normal(size=(50, 3))
    mid, end = two_bone_ik(root, target, pole, 0.4, 0.35)
    assert np.allclose(np.linalg.norm(mid - root, axis=1), 0.4, atol=1e-12)
    assert np.allclose(np.linalg.norm(end - mid, axis=1), 0.35, atol=1e-12)
    reach = np.linalg.norm(target - root, axis=1) < 0.75 - 1e-6
    assert np.allclose(end[reach], target[reach], atol=1e-9)


def test_checks_reject_bad_sequences():
    char = make_character(1.70)
    room = make_room(np.random.default_rng(5), "s")
    free = np.argwhere(room.free.main_component())
    st = standing_params(char, room.free.to_world(free[len(free) // 2])[0], 0.0)
    good = pose_joints(char, st.repeat(60))
    rest = _rest(char)
    sdf = CulledSdf(room.boxes)
    assert check_sequence(good, FPS, sdf, room.surface_height, rest) == []
    sliding = good.copy()
    sliding[:, :, 0] += np.arange(60)[:, None] * 0.01              # 30 cm/s, feet on the ground
    assert any("slide" in p for p in check_sequence(sliding, FPS, sdf, room.surface_height, rest))
    stretched = good.copy()
    stretched[30:, 4, 1] -= 0.01
    assert any("bone" in p for p in check_sequence(stretched, FPS, sdf, room.surface_height, rest))
    wall = [b for b in room.boxes if b.instance_id == -1][0]
    into_wall = good - good[:, :1] + wall.center[None, None] * np.array([1.0, 0.0, 1.0])
    assert any("penetrate" in p for p in check_sequence(into_wall, FPS, sdf, room.surface_height, rest))
    sunk = good.copy()
    sunk[..., 1] -= 0.2
    assert any("below the floor" in p for p in check_sequence(sunk, FPS, sdf, room.surface_height, rest))
    assert any("seat contact" in p for p in check_sequence(good, FPS, sdf, room.surface_height, rest, [(0, 60, 0.4)]))


def test_culled_sdf_matches_exact_sdf_near_the_body(generated):
    room, seq = generated[0]
    pts, _ = capsule_points(seq.joints[::10].astype(np.float64), 5)
    pts = pts.reshape(-1, 3)
    exact, fast = room.sdf(pts), CulledSdf(room.boxes, cutoff=0.3)(pts)
    near = exact < 0.3
    assert np.allclose(fast[near], exact[near], atol=1e-12)
    assert np.all(fast[~near] >= 0.3 - 1e-12)


def test_capsule_table_is_well_formed():
    for a, b, r in CAPSULES:
        assert 0 <= a < 22 and 0 <= b < 22 and 0.0 < r < 0.12
    pts, radii = capsule_points(np.zeros((3, 22, 3)), 4)
    assert pts.shape == (3, len(CAPSULES) * 4, 3) and radii.shape == (len(CAPSULES) * 4,)


def test_sequences_are_deterministic():
    room = make_room(np.random.default_rng(7), "s")
    runs = []
    for _ in range(2):
        try:
            s = make_sequence(room, np.random.default_rng(42), max_seconds=15.0)
            runs.append((s.joints.tobytes(), [a.text for a in s.annotations]))
        except Rejected as e:
            runs.append(str(e))
    assert runs[0] == runs[1]
