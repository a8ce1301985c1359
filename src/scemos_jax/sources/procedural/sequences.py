"""One synthetic sequence: a character performs a chain of 2-5 activities in a room (walk to an
object, sit on it and stand up, lie on a bed and get up, step onto a platform and off, turn,
idle), each with its instruction text. Rejected by the quality checks, it is not returned."""

from __future__ import annotations

import dataclasses

import numpy as np

from scemos_jax.dataset.types import Annotation
from scemos_jax.sources.procedural import actions as act
from scemos_jax.sources.procedural.character import FPS, Character, draw_character
from scemos_jax.sources.procedural.checks import check_sequence
from scemos_jax.sources.procedural.gait import MIN_WALK_DISTANCE, path_length
from scemos_jax.sources.procedural.locomotion import animate_steps, feet_of, turn_steps
from scemos_jax.sources.procedural.motion_curves import nearest_angle
from scemos_jax.sources.procedural.motion_rig import RigParams, pose_joints, standing_params
from scemos_jax.sources.procedural.motion_sdf import CulledSdf
from scemos_jax.sources.procedural.paths import BLEND_TURN, NoPath, path_steps, plan_path
from scemos_jax.sources.procedural.texts import instruction

ACTIVITY_WEIGHTS = {"sit": 0.32, "lie": 0.16, "step": 0.2, "walk": 0.18, "turn": 0.07, "idle": 0.07}
FREE_WALK = 1.5          # m, nearest goal of a walk to a free spot


class Rejected(Exception):
    """The sequence broke a quality rule (checks.py) or could not be built."""


@dataclasses.dataclass
class Sequence:
    """A generated sequence: world joints (T, 22, 3) float32 at `fps`, annotations, the character."""

    joints: np.ndarray
    fps: float
    annotations: list
    height: float
    activities: list


class _Builder:
    """Appends rig frames and annotations while an activity chain is built."""

    def __init__(self, room, char: Character, rng: np.random.Generator, fps: float):
        self.room, self.char, self.rng, self.fps = room, char, rng, fps
        self.parts: list[RigParams] = []
        self.n = 0
        self.annotations: list[Annotation] = []
        self.seated: list[tuple] = []

    @property
    def state(self) -> RigParams:
        return self.parts[-1].last()

    def add(self, p: RigParams) -> tuple[int, int]:
        start = self.n
        self.parts.append(p)
        self.n += len(p)
        return start, self.n

    def annotate(self, start: int, end: int, text: str, action: str, target=None) -> None:
        self.annotations.append(Annotation(int(start), int(end), text, action, target))

    # -- motions --------------------------------------------------------------------------------
    def turn_to(self, yaw: float) -> tuple[int, int]:
        steps = turn_steps(self.char, self.state, yaw)
        if not steps:
            return self.n, self.n
        return self.add(animate_steps(self.char, self.state, steps, self.fps, step_time=0.6)[0])

    def walk_to(self, goal_xz, final_yaw: float | None = None) -> tuple[int, int]:
        """Walk along a planned path to `goal_xz` (the point between the feet), then face
        `final_yaw`. Turns into and out of the path are taken in the first and last steps; only
        what is beyond BLEND_TURN (a target behind) is turned on the spot."""
        start = self.n
        feet = feet_of(self.char, self.state)
        here = 0.5 * (feet[0]["xz"] + feet[1]["xz"])
        path = plan_path(self.room.free, here, goal_xz)
        if len(path) > 2:
            d = path[min(len(path) - 1, 6)] - path[0]
            heading = float(np.arctan2(d[0], d[1]))
            facing = float(self.state.yaw[-1])
            delta = nearest_angle(heading, facing) - facing
            if abs(delta) > BLEND_TURN:
                self.turn_to(facing + delta - np.sign(delta) * BLEND_TURN)
                feet = feet_of(self.char, self.state)
            steps = path_steps(self.char, path, feet, self.room.surface_height,
                               start_yaw=float(self.state.yaw[-1]), end_yaw=final_yaw)
            if steps:
                self.add(animate_steps(self.char, self.state, steps, self.fps,
                                       step_time=float(self.rng.uniform(0.5, 0.6)))[0])
        if final_yaw is not None:
            self.turn_to(final_yaw)
        return start, self.n

    def walked(self, start: int, end: int) -> bool:
        """Whether the pelvis covers MIN_WALK_DISTANCE (with 5 cm to spare) in frames [start, end):
        only such spans are annotated as walks."""
        if end <= start:
            return False
        pelvis = RigParams.concat(self.parts).pelvis[start:end][:, [0, 2]]
        return path_length(pelvis, self.fps) >= MIN_WALK_DISTANCE + 0.05

    def idle(self, seconds: float) -> tuple[int, int]:
        return self.add(act.idle(self.char, self.state, self.fps, seconds, self.rng))


def _objects(room, affordance):
    return [o for o in room.objects if affordance in o.affordances]


def _sit(b: _Builder, obj) -> None:
    a = obj.affordances["seat"]
    places = a.get("places") or [a["center"]]
    spot = places[int(b.rng.integers(len(places)))]
    seat = act.solve_seat(b.char, spot, float(a["yaw"]), float(a["height"]), float(a["size"][1]))
    combined = b.rng.random() < 0.5
    w0, w1 = b.walk_to(seat.stance_xz, seat.yaw)
    s0, s1 = b.add(act.sit_down(b.char, b.state, seat, b.fps))
    down = b.parts[-1]
    h0, h1 = b.idle(float(b.rng.uniform(1.5, 4.0)))
    b.seated.append((h0, h1, seat.height))
    if not b.walked(w0, w1):
        b.annotate(w0, h1, instruction(b.rng, "sit", obj.name), "sit", obj.instance_id)
    elif combined:
        b.annotate(w0, h1, instruction(b.rng, "walk_sit", obj.name), "sit", obj.instance_id)
    else:
        b.annotate(w0, w1, instruction(b.rng, "walk", obj.name), "walk", obj.instance_id)
        b.annotate(s0, h1, instruction(b.rng, "sit", obj.name), "sit", obj.instance_id)
    u0, u1 = b.add(_stand(down, b))
    b.annotate(u0, u1, instruction(b.rng, "stand_up", obj.name), "stand_up", obj.instance_id)


def _stand(down: RigParams, b: _Builder) -> RigParams:
    """The time reverse of a sit (or lie) segment, continuing from the current (held) state."""
    back = down.reversed()
    first = b.state
    # The reversed segment starts one frame after the pose it ended on; the hold has moved it a
    # little (breathing), so blend that residual out over the first half second.
    n = min(len(back), int(0.5 * b.fps))
    w = np.zeros(len(back))
    w[:n] = 1.0 - np.arange(1, n + 1) / n
    for k in ("pelvis", "lean", "arm_flex"):
        start_val = getattr(first, k)[-1]
        ref = getattr(down, k)[-1]
        arr = getattr(back, k)
        arr += (start_val - ref)[None] * w.reshape((-1,) + (1,) * (arr.ndim - 1))
    return RigParams(**{k: getattr(back, k)[1:] for k in back.__dataclass_fields__}) if len(back) > 1 else back


def _lie(b: _Builder, obj) -> None:
    a = obj.affordances["lie"]
    c, head = np.asarray(a["center"], float), float(a["yaw"])
    hd = np.array([np.sin(head), np.cos(head)])
    side_vec = np.asarray(a["front"], float) - c
    if abs(float(side_vec @ hd)) > 0.3:
        raise act.Infeasible("the bed is approached from its foot end")
    sdir = side_vec - hd * float(side_vec @ hd)
    sdir /= np.linalg.norm(sdir)
    lying, axis_xz = act.solve_lying(b.char, a, 0)
    out_yaw = float(np.arctan2(sdir[0], sdir[1]))
    depth = 0.6
    seat = act.solve_seat(b.char, axis_xz + sdir * (float(a["size"][0]) / 2 - depth / 2), out_yaw,
                          float(a["height"]), depth)
    w0, w1 = b.walk_to(seat.stance_xz, seat.yaw)
    s0, _ = b.add(act.sit_down(b.char, b.state, seat, b.fps))
    sit_seg = b.parts[-1]
    _, l1 = b.add(act.lie_down(b.char, b.state, lying, b.fps))
    lie_seg = b.parts[-1]
    _, h1 = b.idle(float(b.rng.uniform(2.0, 5.0)))
    separate, walked = b.rng.random() < 0.5, b.walked(w0, w1)
    if walked and separate:
        b.annotate(w0, w1, instruction(b.rng, "walk", obj.name), "walk", obj.instance_id)
        b.annotate(s0, h1, instruction(b.rng, "lie", obj.name), "lie", obj.instance_id)
    else:
        b.annotate(w0, h1, instruction(b.rng, "walk_lie" if walked else "lie", obj.name), "lie", obj.instance_id)
    g0, _ = b.add(_stand(lie_seg, b))
    _, g1 = b.add(_stand(sit_seg, b))
    b.annotate(g0, g1, instruction(b.rng, "get_up", obj.name), "get_up", obj.instance_id)


def _step(b: _Builder, obj) -> None:
    a = obj.affordances["step"]
    w0, w1 = b.walk_to(np.asarray(a["front"], float), float(a["yaw"]))
    if b.walked(w0, w1) and b.rng.random() < 0.5:
        b.annotate(w0, w1, instruction(b.rng, "walk", obj.name), "walk", obj.instance_id)
        u0 = w1
    else:
        u0 = w0
    p, _ = act.step_onto(b.char, b.state, a, b.room.surface_height, b.fps)
    _, u1 = b.add(p)
    _, h1 = b.idle(float(b.rng.uniform(1.0, 2.5)))
    b.annotate(u0, h1, instruction(b.rng, "step_up", obj.name), "step_up", obj.instance_id)
    p, _ = act.step_off(b.char, b.state, a, b.room.surface_height, b.fps)
    d0, d1 = b.add(p)
    b.annotate(d0, d1, instruction(b.rng, "step_down", obj.name), "step_down", obj.instance_id)


def _walk(b: _Builder) -> None:
    """Walk to an object or to a free spot at least FREE_WALK m away; a walk that covers less
    than MIN_WALK_DISTANCE is not kept."""
    free = b.room.free.to_world(np.argwhere(b.room.free.main_component()))
    here = b.state.pelvis[-1, [0, 2]]
    if b.rng.random() < 0.6 and b.room.objects:
        obj = b.room.objects[int(b.rng.integers(len(b.room.objects)))]
        centre = 0.5 * (np.asarray(obj.bbox_min)[[0, 2]] + np.asarray(obj.bbox_max)[[0, 2]])
        goal = free[int(np.argmin(np.linalg.norm(free - centre, axis=1)))]
        text, target = instruction(b.rng, "walk", obj.name), obj.instance_id
    else:
        far = free[np.linalg.norm(free - here, axis=1) >= FREE_WALK]
        if len(far) == 0:
            raise act.Infeasible(f"no free spot {FREE_WALK} m away")
        goal = far[int(b.rng.integers(len(far)))]
        text, target = instruction(b.rng, "walk_free"), None
    w0, w1 = b.walk_to(goal)
    if not b.walked(w0, w1):
        raise act.Infeasible(f"the walk covers less than {MIN_WALK_DISTANCE} m")
    b.annotate(w0, w1, text, "walk", target)


def _turn(b: _Builder) -> None:
    delta = float(b.rng.choice([-1, 1]) * b.rng.uniform(np.radians(80), np.radians(180)))
    t0, t1 = b.turn_to(float(b.state.yaw[-1]) + delta)
    if t1 > t0:
        kind = "turn around" if abs(delta) > np.radians(150) else None
        text = kind or instruction(b.rng, "turn", None, "left" if delta > 0 else "right")
        b.annotate(t0, t1, text, "turn", None)


def make_sequence(room, rng: np.random.Generator, fps: float = FPS, max_seconds: float = 40.0,
                  min_activities: int = 2, max_activities: int = 5, char: Character | None = None) -> Sequence:
    """Build one checked sequence in `room`; raises Rejected if it cannot be built or breaks a rule."""
    char = char or draw_character(rng)
    free = np.argwhere(room.free.main_component())
    if len(free) == 0:
        raise Rejected("the room has no free space")
    start = room.free.to_world(free[int(rng.integers(len(free)))])[0]
    b = _Builder(room, char, rng, fps)
    b.add(standing_params(char, start, float(rng.uniform(-np.pi, np.pi))))
    b.idle(float(rng.uniform(0.5, 1.5)))
    wanted = int(rng.integers(min_activities, max_activities + 1))
    done, tries = [], 0
    names = list(ACTIVITY_WEIGHTS)
    weights = np.array([ACTIVITY_WEIGHTS[k] for k in names])
    while len(done) < wanted and tries < 4 * wanted and b.n < max_seconds * fps:
        tries += 1
        kind = names[int(rng.choice(len(names), p=weights / weights.sum()))]
        saved = (list(b.parts), b.n, list(b.annotations), list(b.seated))
        try:
            if kind in ("sit", "lie", "step"):
                cands = _objects(room, {"sit": "seat", "lie": "lie", "step": "step"}[kind])
                if not cands:
                    continue
                obj = cands[int(rng.integers(len(cands)))]
                {"sit": _sit, "lie": _lie, "step": _step}[kind](b, obj)
            elif kind == "walk":
                _walk(b)
            elif kind == "turn":
                _turn(b)
            else:
                h0, h1 = b.idle(float(rng.uniform(1.5, 3.0)))
                b.annotate(h0, h1, instruction(rng, "idle"), "idle", None)
            done.append(kind)
        except (act.Infeasible, NoPath):
            b.parts, b.n, b.annotations, b.seated = saved
    if len(done) < min_activities:
        raise Rejected(f"only {len(done)} activities fit")
    b.idle(float(rng.uniform(0.3, 1.0)))
    params = RigParams.concat(b.parts)
    joints = pose_joints(char, params)
    rest = np.array([char.ankle_height, char.toe_height, char.ankle_height, char.toe_height])
    problems = check_sequence(joints.astype(np.float32), fps, CulledSdf(room.boxes), room.surface_height, rest,
                              b.seated, b.annotations)
    if problems:
        raise Rejected("; ".join(problems))
    return Sequence(joints.astype(np.float32), fps, b.annotations, char.height, done)
