"""`generate(...)`: text + scene -> world joints, for a batch of scenes at once.

    from scemos_jax.generate import load_models, generate
    models = load_models("runs/demo/work")
    [motion] = generate(models, [scene], ["walk to the sofa and sit down"], frames=80, seed=0)
    motion.joints  # (T, 22, 3) metres, world frame, at motion.fps

Scenes are dataset `Scene`s, trimeshes or mesh paths. Each motion gets a list of chained
instructions (all motions in one call the same number). Starts default to a free spot of each
scene and the heading towards its free area. The loop is `loop.RecursiveLoop`; afterwards the
refiner's root velocities replace the decoded ones (unless goal steering chose the root:
`default_refine`), the features become world joints, and the scene projection moves each frame's
body out of the solids it is in (`projection.py`; `project=False` leaves it).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from scemos_jax.errors import ScemosError
from scemos_jax.generate import projection
from scemos_jax.generate.candidates import check_candidates, choose
from scemos_jax.generate.goals import check_targets
from scemos_jax.generate.loop import Forcing, RecursiveLoop, Request, Sensors, static_key
from scemos_jax.generate.sampling import Sampling
from scemos_jax.generate.sensing import BatchHeightMaps, BevRenderers
from scemos_jax.generate.start import free_start
from scemos_jax.scene.mesh_io import load_mesh
from scemos_jax.motion import MotionOrigin, joints_from_features, with_trajectory

SCENE_SOURCES = ("generated", "ground_truth")  # where each token's height map is read
BEV_SEED = 0  # the seed the training cache renders BEVs with (features/cache.py)


@dataclasses.dataclass
class GeneratedMotion:
    """One generated motion. joints: (T, 22, 3) float32 world metres at `fps` (model rate);
    unrefined_joints: the same before the refiner replaced the root velocities; features: (T, 263)
    SI-unit features of `joints`; tokens: (n,) codes; heightmaps: (n, g, g) the decoder's input per
    token, sampled at map_poses (n, 3) (x, z, yaw); spans: (start, end) frames of each text;
    start: (x, z) metres, yaw radians; timing: seconds (shared by the batch it was made in);
    goals: (c, 2) world (x, z) metres of the goal a goal-input planner was given at each of its c
    BEV captures, goal_frames: (c,) the model frame each capture began at (both empty otherwise);
    shift / unrefined_shift: (T, 22, 3) metres the scene projection added to each joint of `joints` /
    `unrefined_joints` (generate/projection.py: the seat slide and one root offset per frame on
    every joint, plus the leg fix at knees, ankles and toes; zeros without it): `features` are those of `joints - shift`.
    candidate: which of the call's `candidates` was kept (0 with one), candidate_scores: (candidates,)
    the scene check's score of each (generate/candidates.py; None with one)."""

    joints: np.ndarray
    fps: float
    scene_id: str
    texts: list
    seed: int
    timing: dict
    unrefined_joints: np.ndarray
    features: np.ndarray
    tokens: np.ndarray
    heightmaps: np.ndarray
    map_poses: np.ndarray
    spans: list
    start: np.ndarray
    yaw: float
    goals: np.ndarray
    goal_frames: np.ndarray
    shift: np.ndarray
    unrefined_shift: np.ndarray
    candidate: int = 0
    candidate_scores: np.ndarray | None = None


@dataclasses.dataclass(frozen=True)
class Ablations:
    """The evaluation's and the benchmarks' switches of `generate`; the defaults are what a user gets.

    scene_source="ground_truth" reads token t's height map at ground_truth_poses (B, n, 3) (x, z,
    yaw) instead of the generated root; teacher_tokens (B, n) replace the planner's samples (the
    "teacher-forced GT tokens" row); bev_scenes (B scenes) renders motion b's BEVs from bev_scenes[b]
    instead of its own scene, aimed at motion b's own (current) root, while its height maps still
    come from scenes[b] (the "SceMoS, BEV shuffled" row). For timing comparisons only (same
    results): no_cache re-runs the planner's prefix per token, no_stream decodes the whole window
    per token.
    """

    scene_source: str = "generated"
    ground_truth_poses: Any = None
    teacher_tokens: Any = None
    bev_scenes: Sequence[Any] | None = None
    no_cache: bool = False
    no_stream: bool = False


_MAX_LOOPS = 8  # compiled loops kept per Models


def get_loop(models: Any, sampling: Sampling, batch: int, bev_every: int | None, no_cache: bool,
             no_stream: bool = False) -> RecursiveLoop:
    """The compiled loop for (batch, static sampling choices, bev_every, no_cache, no_stream), kept
    in `models.compiled` so repeated calls with the same shapes never recompile."""
    bev_every = int(bev_every or models.bev_every)
    loops = models.compiled.setdefault("loops", {})
    key = (static_key(sampling), int(batch), bev_every, bool(no_cache), bool(no_stream))
    if key not in loops or loops[key].m is not models:  # a dataclasses.replace copy shares the dict
        if len(loops) >= _MAX_LOOPS:
            loops.pop(next(iter(loops)))
        loops[key] = RecursiveLoop(models, sampling, batch, bev_every=bev_every, no_cache=no_cache,
                                   no_stream=no_stream)
    return loops[key]


def _repeat_rows(a: Any, b: int, n: int) -> np.ndarray | None:
    """(B, ...) per-motion values -> (B * n, ...), each row n times in a row (None stays None)."""
    if a is None:
        return None
    a = np.asarray(a, np.float64)
    return np.repeat(a if a.ndim and len(a) == b else a.reshape(b, -1), n, axis=0)  # (2,) starts of one motion too


def default_steer(models: Any) -> float:
    """Goal steering's default strength for these models: steering.DEFAULT_STRENGTH for a goal-input
    planner whose code motion table is at hand, else 0 (the planner alone)."""
    from scemos_jax.generate.steering import DEFAULT_STRENGTH

    usable = bool(getattr(models.planner, "goal_input", False)) and models.code_motion is not None
    return DEFAULT_STRENGTH if usable else 0.0


def default_refine(steer: float) -> bool:
    """Whether the refiner's root replaces the decoded one by default: only without goal steering.
    Steering chose each token from the decoded root's pose, toward the goal; the refiner re-derives
    the root from the body's motion alone and undoes those corrections (on the validation rooms it
    cost 0.05 of navigation goal reach and 0.16 of on-target success; BENCHMARKS.md)."""
    return not float(steer)


def _distinct(scenes: list) -> tuple[list, list[int]]:
    """Distinct scenes by object identity (each gets one mesh tile, one BEV renderer) and each one's index."""
    distinct, index_of = [], []
    for sc in scenes:
        for i, d in enumerate(distinct):
            if d is sc:
                index_of.append(i)
                break
        else:
            distinct.append(sc)
            index_of.append(len(distinct) - 1)
    return distinct, index_of


def scene_id_of(scene: Any) -> str:
    return str(getattr(scene, "id", None) or (scene if isinstance(scene, str) else "mesh"))


def _instructions(texts: Any, b: int) -> list[list[str]]:
    """Normalise `texts` to B lists of K strings (same K for all)."""
    if isinstance(texts, str):
        texts = [[texts]] * b
    texts = [[t] if isinstance(t, str) else list(t) for t in texts]
    if len(texts) == 1 and b > 1:
        texts = texts * b
    if len(texts) != b:
        raise ScemosError(f"got {len(texts)} instruction lists for {b} scenes")
    counts = {len(t) for t in texts}
    if len(counts) != 1 or 0 in counts:
        raise ScemosError(f"every motion needs the same, non-zero number of instructions, got {sorted(counts)}")
    return texts


def _refine(models: Any, features: list[np.ndarray], length: int) -> list[np.ndarray]:
    """Normalised features per motion -> the same with the refiner's root velocities (SI units out)."""
    mean, std = np.asarray(models.stats.mean, np.float64), np.asarray(models.stats.std, np.float64)
    si = [f * std + mean for f in features]
    if models.refiner is None:
        return si
    # One compiled shape: every motion edge-padded to the budget (the refiner is a conv net).
    batch = np.stack([np.pad(f, ((0, length - len(f)), (0, 0)), mode="edge") if len(f) else
                      np.zeros((length, f.shape[1])) for f in features]).astype(np.float32)
    fn, params = _refiner_fn(models)
    traj = np.asarray(fn(params, jnp.asarray(batch)), np.float64)
    traj = traj * std[:3] + mean[:3]
    return [with_trajectory(s, traj[i, :len(s), 0], traj[i, :len(s), 1:3]) for i, s in enumerate(si)]


def _refiner_fn(models: Any):
    held = models.compiled.get("refiner")
    if held is None or held[0] is not models:
        fn = jax.jit(lambda p, x: models.refiner.apply({"params": p}, x))
        held = models.compiled["refiner"] = (models, fn, jax.device_put(models.refiner_params))
    return held[1], held[2]


def generate(models: Any, scenes: Sequence[Any], texts: Any, starts: Any = None, yaws: Any = None, *,
             frames: int = 80, cfg_scale: float | None = None, seed: int = 0, temperature: float | None = None,
             top_k: int | None = None, greedy: bool = False, bev_every: int | None = None,
             stop_at_end: bool = True, refine: bool | None = None, goal_targets: Any = None, steer: float | None = None,
             approach: bool = True, settle: bool = True, project: bool = True, candidates: int = 1,
             progress: bool = False, ablations: Ablations | None = None) -> list[GeneratedMotion]:
    """Generate one motion per scene (B = len(scenes)) in one batched loop.

    texts: a string, a list of B strings, or B lists of chained instructions. starts: (B, 2) world
    (x, z) metres or None (a free spot); yaws: (B,) radians or None. frames: the budget in model
    frames (rounded up to whole tokens); a motion is shorter when its last instruction ends (END)
    first, unless stop_at_end=False. cfg_scale / temperature / top_k default to the planner
    config's `sampling` block. refine: the refiner's root velocities replace the decoded ones
    (None: `default_refine(steer)`, yes without goal steering, no with it). goal_targets (B, 2) world
    (x, z) metres: where to go, for a goal-input planner (model.goal_input), given at every BEV
    capture in the body frame of the pose there instead of its goal head's estimate (the "SceMoS,
    oracle goal" row of the evaluation; generate/goals.py). steer: goal steering's strength
    (generate/steering.py; 0 is the planner alone; None: steering.DEFAULT_STRENGTH where the planner
    has a goal input and the models carry the code motion table, else 0); approach: steer a goal on
    a seat or bed toward the floor beside it first (steering.approach_point); settle: end the
    instruction of a motion once it sits or lies still there (steering.settled). project: the scene
    projection moves each frame's body out of the solids it is in (generate/projection.py). candidates:
    generate each motion this many times in one batch and keep the one that a scene check prefers
    (generate/candidates.py: settled on the seat or bed at its goal, else nearest the goal; needs a
    goal-input planner). ablations: the evaluation's and the benchmarks' switches (`Ablations`).
    """
    ab = ablations or Ablations()
    scenes = list(scenes)
    b = len(scenes)
    if ab.bev_scenes is not None and len(ab.bev_scenes) != b:
        raise ScemosError(f"bev_scenes: got {len(ab.bev_scenes)} scenes for {b} motions")
    n_cand = check_candidates(candidates, bool(getattr(models.planner, "goal_input", False)), ab.teacher_tokens)
    if n_cand > 1:
        rep = functools.partial(_repeat_rows, b=b, n=n_cand)
        many = generate(models, [sc for sc in scenes for _ in range(n_cand)],
                        [t for t in _instructions(texts, b) for _ in range(n_cand)], rep(starts), rep(yaws),
                        frames=frames, cfg_scale=cfg_scale, seed=seed, temperature=temperature, top_k=top_k,
                        greedy=greedy, bev_every=bev_every, stop_at_end=stop_at_end, refine=refine,
                        goal_targets=rep(goal_targets), steer=steer, approach=approach, settle=settle,
                        project=project, progress=progress,
                        ablations=dataclasses.replace(
                            ab, ground_truth_poses=rep(ab.ground_truth_poses),
                            bev_scenes=None if ab.bev_scenes is None else
                            [sc for sc in ab.bev_scenes for _ in range(n_cand)]))
        return choose(many, n_cand, int(models.tokenizer.frames_per_token))
    scene_source, ground_truth_poses, bev_scenes = ab.scene_source, ab.ground_truth_poses, ab.bev_scenes
    t_all = time.perf_counter()
    if b == 0:
        raise ScemosError("generate: no scenes")
    if scene_source not in SCENE_SOURCES:
        raise ScemosError(f"scene_source must be one of {SCENE_SOURCES}, got {scene_source!r}")
    if scene_source == "ground_truth" and ground_truth_poses is None:
        raise ScemosError("scene_source='ground_truth' needs ground_truth_poses (B, n_tokens, 3)")
    if int(frames) < 1:
        raise ScemosError(f"frames must be positive, got {frames}")
    instr = _instructions(texts, b)
    targets = check_targets(models.planner, goal_targets, b)
    if steer is None:
        steer = default_steer(models)
    if not np.isfinite(steer) or steer < 0:
        raise ScemosError(f"steer must be a finite strength >= 0, got {steer}")
    if refine is None:
        refine = default_refine(steer)
    s = models.sampling
    sampling = Sampling(temperature=float(s.get("temperature", 1.0) if temperature is None else temperature),
                        top_k=int(s.get("top_k", 0) if top_k is None else top_k),
                        cfg_scale=float(s.get("guidance_scale", 1.0) if cfg_scale is None else cfg_scale),
                        greedy=bool(greedy))
    fpt = int(models.tokenizer.frames_per_token)
    n_tokens = -(-int(frames) // fpt)
    distinct, scene_of = _distinct(scenes)
    if bev_scenes is None:
        bev_distinct, bev_of = distinct, scene_of
    else:
        bev_scenes = list(bev_scenes)
        bev_distinct, bev_of = _distinct(bev_scenes)
    t0 = time.perf_counter()
    start_xz = np.zeros((b, 2))
    start_yaw = np.zeros(b)
    found = {}
    for i, sc in enumerate(scenes):
        if starts is None or yaws is None:
            if scene_of[i] not in found:
                found[scene_of[i]] = free_start(sc, seed=seed, ceiling_cut=models.ceiling_cut)
            xz, yaw = found[scene_of[i]]
        start_xz[i] = xz if starts is None else np.asarray(starts, np.float64).reshape(b, 2)[i]
        start_yaw[i] = yaw if yaws is None else np.asarray(yaws, np.float64).reshape(b)[i]
    t_start = time.perf_counter() - t0
    t0 = time.perf_counter()
    n_instr = len(instr[0])
    # Every instruction of every motion in one encoder call (row k·B + i: instruction k of motion i).
    feats, mask = models.text_encoder.encode([instr[i][k] for k in range(n_instr) for i in range(b)],
                                             max_length=models.text_len)
    feats, mask = np.asarray(feats, np.float32), np.asarray(mask, bool)
    encoded = [(feats[k * b:(k + 1) * b], mask[k * b:(k + 1) * b]) for k in range(n_instr)]
    t_text = time.perf_counter() - t0
    uses_maps = models.tokenizer.scene_repr != "none"
    heights = (BatchHeightMaps(distinct, scene_of, models.grid, models.radius, models.ceiling_cut)
               if uses_maps else None)
    renderers = BevRenderers(bev_distinct, models.bev_size, models.ceiling_cut, models.bev_view, models.bev_extent)
    encode_bev = None if models.image_encoder is None else models.image_encoder.encode
    loop = get_loop(models, sampling, b, bev_every, ab.no_cache, ab.no_stream)
    try:
        request = Request(texts=encoded, starts=start_xz, yaws=start_yaw, n_tokens=n_tokens, seed=seed,
                          sampling=sampling, stop_at_end=stop_at_end, goal_targets=targets, steer=float(steer),
                          approach=bool(approach), settle=bool(settle))
        sensors = Sensors(heights=heights, encode_bev=encode_bev,
                          render_bev=lambda i, xz, yaw: renderers.render(bev_of[i], xz, yaw, seed=BEV_SEED))
        forcing = Forcing(map_poses=None if scene_source == "generated" else np.asarray(ground_truth_poses, np.float64),
                          tokens=None if ab.teacher_tokens is None else np.asarray(ab.teacher_tokens, np.int32))
        result = loop.run(request, sensors, forcing, progress=progress)
    finally:
        if heights is not None:
            heights.close()
    t0 = time.perf_counter()
    unrefined = [f * np.asarray(models.stats.std, np.float64) + np.asarray(models.stats.mean, np.float64)
                 for f in result.features]
    refined = _refine(models, result.features, n_tokens * fpt) if refine else unrefined
    t_refine = time.perf_counter() - t0
    timing = {**result.timing, "text_s": t_text, "start_s": t_start, "refiner_s": t_refine, "projection_s": 0.0}
    t0 = time.perf_counter()
    fields = [projection.scene_field(load_mesh(sc)) for sc in distinct] if project else []  # once per scene
    timing["projection_s"] += time.perf_counter() - t0  # a scene's first build included
    out = []
    for i in range(b):
        if len(refined[i]) == 0:
            raise ScemosError(f"motion {i} ({scene_id_of(scenes[i])}) ended before its first token")
        origin = MotionOrigin(x=np.float64(start_xz[i, 0]), z=np.float64(start_xz[i, 1]), yaw=np.float64(start_yaw[i]))
        joints = np.asarray(joints_from_features(refined[i], origin, models.fps), np.float64)
        raw = np.asarray(joints_from_features(unrefined[i], origin, models.fps), np.float64)
        shift, raw_shift = np.zeros(joints.shape), np.zeros(raw.shape)
        if project:
            t0 = time.perf_counter()
            shift = projection.project(joints, fields[scene_of[i]])
            raw_shift = shift if refined is unrefined else projection.project(raw, fields[scene_of[i]])
            timing["projection_s"] += time.perf_counter() - t0
        out.append(GeneratedMotion(
            joints=np.asarray(joints + shift, np.float32), fps=float(models.fps), scene_id=scene_id_of(scenes[i]),
            texts=list(instr[i]), seed=int(seed), timing=timing,
            unrefined_joints=np.asarray(raw + raw_shift, np.float32),
            features=np.asarray(refined[i], np.float32), tokens=result.tokens[i], heightmaps=result.maps[i],
            map_poses=result.map_poses[i], spans=result.spans[i], start=start_xz[i].copy(), yaw=float(start_yaw[i]),
            goals=result.goals[i], goal_frames=result.goal_tokens[i] * fpt,
            shift=shift.astype(np.float32), unrefined_shift=raw_shift.astype(np.float32)))
    timing["total_s"] = time.perf_counter() - t_all
    return out
