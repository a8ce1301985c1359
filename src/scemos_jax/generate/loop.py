"""The recursive inference loop, B motions advancing together.

Per instruction k and per chunk of at most `bev_every` tokens (the planner config's data.bev_stride):
  1. BEV: render each motion's scene at its CURRENT root and heading (the configured view: the
     corner view by Mitsuba, or the overhead view cast with Embree), so no chunk reads a stale one; encode it
     (the planner's BEV CNN, or DINOv2 features), and run the condition prefix [text_k | BEV] once
     into the planner's key/value cache (2B rows with guidance: conditional and both-dropped).
  2. Context: feed the motion's last `context_tokens` tokens (the same count for the whole batch:
     the smallest history among the motions still generating), or BOS when there are none, so the
     plan goes on where it was.
  3. Tokens, three jitted functions each (sample, then decode on a second thread while the planner
     is fed):
       a. height map (B, g, g) sampled by Embree at the current root (the last frame of the
          previous token; token 0: the start) -- one call for all B roots;
       b. sample token t from the guided logits (greedy / temperature / top-k; END allowed after
          the instruction's first token when `stop_at_end`; END forced once a motion has settled
          on the seat or bed steering led it to, `Request.settle`);
       c. write (token, map) into the decoder window (W tokens; once full it slides by one) and
          decode token t's 4 frames (B, 4, 263): by the streaming causal decoder while the window
          has room, by decoding the whole window once it slides (`decoder_steps.py`);
       d. feed the token to the planner (cache) -> the logits of token t+1.
     On the host the 4 frames are denormalised and the root integrated (float64, the arithmetic
     of motion.trajectory) to the last frame of token t: the next map is sampled there.
  END (or the instruction's share of the frame budget) closes an instruction; the next one
  starts at step 1 with its own text and the tokens so far as context.
After the loop the refiner's root velocities replace the decoded ones, unless goal steering chose
the root (`api.default_refine`).

A goal-input planner (model.goal_input) also gets, at every BEV capture, a goal in the body frame
of the current pose (generate/goals.py): its goal head's reading of that capture's BEV and text, or
the world target of `goal_targets` (B, 2) (the oracle row); the conditional rows carry it, the
unconditional rows drop it with the BEV. Each capture's goal is recorded in world (x, z).
With `Request.steer` > 0 every token's guided logits get generate/steering.py's bias toward the
latest capture's goal (the models' code_motion table) before sampling.

Evaluation ablations only (`Forcing`): `map_poses` (B, N, 3) samples token t's map at given
(x, z, yaw) poses (ground-truth geometry) instead of the generated root; `tokens` (B, N) replace the
planner's samples (teacher forcing). Shapes under jit are fixed per (batch, models), so no token recompiles.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import time
import weakref
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from scemos_jax.errors import ScemosError
from scemos_jax.generate import decoder_steps, goals, planner_steps, steering
from scemos_jax.generate.sampling import Sampling, mask_end, sample_tokens
from scemos_jax.models.planner import special_ids
from scemos_jax.motion.layout import FEATURE_DIM
from scemos_jax.motion.origin import MotionOrigin
from scemos_jax.motion.trajectory import decode_host


@dataclasses.dataclass
class LoopResult:
    """Per motion b: features[b] (4·n_b, 263) normalised, tokens[b] (n_b,), maps[b] (n_b, g, g) the
    decoder's height maps, map_poses[b] (n_b, 3) (x, z, yaw) where each was sampled, spans[b] the
    (start, end) model frames of each instruction; timing in seconds; goals[b] (c_b, 2) world (x, z)
    of the goal given at each of its BEV captures and goal_tokens[b] (c_b,) the token each capture
    began at (empty without a goal input)."""

    features: list
    tokens: list
    maps: list
    map_poses: list
    spans: list
    timing: dict
    goals: list
    goal_tokens: list


@dataclasses.dataclass(frozen=True)
class Request:
    """What to generate for B motions. texts: K instructions, each already encoded as (features
    (B, Lt, D), mask (B, Lt)); starts (B, 2) world metres, yaws (B,) radians; n_tokens: the token
    budget per motion; sampling: temperature and guidance scale (its static choices must be the
    loop's); goal_targets (B, 2) world (x, z) goals for a goal-input planner (None: its goal head's
    estimates); steer: goal steering's strength (0: the planner alone; needs a goal input and
    models.code_motion); approach: lead a goal on a seat or bed by the floor beside it; settle: end
    the instruction of a motion that has settled on such a goal (steering.settled)."""

    texts: list
    starts: np.ndarray
    yaws: np.ndarray
    n_tokens: int
    seed: int
    sampling: Sampling
    stop_at_end: bool = True
    goal_targets: np.ndarray | None = None
    steer: float = 0.0
    approach: bool = True
    settle: bool = True


@dataclasses.dataclass(frozen=True)
class Sensors:
    """How the loop sees each motion's scene. heights: `.sample(xz (B, 2), yaw (B,)) -> (B, g, g)`,
    or None for a scene-agnostic decoder; render_bev(b, xz, yaw) -> uint8 image; encode_bev: images
    (B, S, S, 3) -> (B, 49, D), or None when the planner's own CNN takes the images."""

    heights: Any
    render_bev: Callable
    encode_bev: Callable | None = None


@dataclasses.dataclass(frozen=True)
class Forcing:
    """The evaluation's overrides, each (B, >= n_tokens, ...): map_poses (x, z, yaw) where token t's
    height map is read instead of the generated root; tokens replace the planner's samples."""

    map_poses: np.ndarray | None = None
    tokens: np.ndarray | None = None


@dataclasses.dataclass
class _Progress:
    """The batch's state between token steps (host side)."""

    pose: np.ndarray  # (B, 3) x, z, yaw at the last decoded frame
    pending: np.ndarray  # (B, 3) that frame's root velocity, integrated by the next token
    dec: Any  # the decoder window (device)
    used: np.ndarray  # (B,) tokens emitted so far
    history: list
    feats: list
    maps: list
    map_poses: list
    spans: list
    goals: list
    goal_tokens: list
    step_index: int = 0
    goal_world: np.ndarray | None = None  # (B, 2) the latest capture's goal
    steer_world: np.ndarray | None = None  # (B, 2) where steering leads: the goal or its approach point
    settled: np.ndarray | None = None  # (B,) tokens in a row each motion has been settled on its raised goal
    last_si: np.ndarray | None = None  # (B, frames per token, 263) each motion's last decoded token, SI units


def integrate(pose: np.ndarray, pending: np.ndarray, frames: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Advance (x, z, yaw) pose (B, 3) over the pending velocity (B, 3) and frames[:, :-1]; returns the
    pose at the last frame and that frame's velocity (the next pending). frames: (B, F, 263) SI units.

    The root integration of `motion.trajectory.decode_host`, resumed token by token from `pose`.
    """
    vel = np.concatenate([pending[:, None], frames[:, :, :3]], axis=1).astype(np.float64)  # (B, F+1, 3)
    origin = MotionOrigin(x=pose[:, 0], z=pose[:, 1], yaw=pose[:, 2])
    yaw, xz = decode_host(vel[..., 0], vel[..., 1:3], origin, fps)  # state F: after all velocities but the last
    return np.stack([xz[:, -1, 0], xz[:, -1, 1], yaw[:, -1]], axis=1), vel[:, -1]


def static_key(sampling: Sampling) -> tuple:
    """The sampling choices that change the compiled program."""
    return (sampling.guided, sampling.is_greedy, int(sampling.top_k))


class RecursiveLoop:
    """Holds the jitted planner/decoder steps for one (models, batch size, static sampling choices).

    models: a `generate.load.Models`. sampling: only its static parts (guided, greedy, top_k) shape
    the compiled program; the temperature and guidance scale are given to `run`. no_cache: re-run the planner's whole prefix per token (the
    benchmark's comparison). bev_every: tokens between BEV re-captures (default: models.bev_every).
    """

    def __init__(self, models: Any, sampling: Sampling, batch: int, *, bev_every: int | None = None,
                 no_cache: bool = False, no_stream: bool = False):
        self.m = models
        self.sampling = sampling
        self.batch = int(batch)
        self.bev_every = int(bev_every or models.bev_every)
        self.window = int(models.window_tokens)
        self.context = int(models.context_tokens)
        self.ids = special_ids(models.codebook_size)
        self.no_cache = bool(no_cache)
        self.no_stream = bool(no_stream)  # decode the whole window every token (the benchmark's comparison)
        planner, vq = models.planner, models.tokenizer
        self.fpt = int(vq.frames_per_token)
        if self.bev_every < 1:
            raise ScemosError(f"bev_every must be at least 1 token, got {self.bev_every}")
        self.seq_len = max(self.context, 1) + self.bev_every + 1
        if self.seq_len > planner.max_len:
            raise ScemosError(f"context ({self.context}) + bev_every ({self.bev_every}) + 1 exceeds the planner's "
                              f"max_len {planner.max_len}; lower bev_every")
        guided = sampling.guided
        greedy, top_k = sampling.is_greedy, int(sampling.top_k)
        uses_maps = vq.scene_repr != "none"
        # On the device once: numpy weights would be copied host-to-device on every call.
        self.planner_params, self.tokenizer_vars = jax.device_put((models.planner_params, models.tokenizer_vars))
        gen_planner, self.gen_params = planner_steps.generation_planner(planner, self.planner_params, self.seq_len)
        self._bev = jax.jit(lambda p, v: planner_steps.bev_features(planner, p, v))
        self.goal_input = bool(planner.goal_input)
        if planner.predict_goal:  # the goal head reads the BEV as the planner takes it (images or features)
            self._locate = jax.jit(lambda p, t, m, v: planner.apply({"params": p}, t, m, v, method="locate"))
        if self.no_cache:
            start = lambda p, t, m, v, g: planner_steps.full_start(gen_planner, t, m, v, guided, self.seq_len, g)  # noqa: E731
            feed = lambda p, s, tok, sc: planner_steps.full_feed(gen_planner, p, s, tok, sc, guided)  # noqa: E731
        else:
            start = lambda p, t, m, v, g: {"cache": planner_steps.prefix_cache(gen_planner, p, t, m, v, False, g)}  # noqa: E731
            feed = lambda p, s, tok, sc: planner_steps.cached_feed(gen_planner, p, s, tok, sc, guided)  # noqa: E731
            self._null = jax.jit(lambda p, t, m, v: planner_steps.null_cache(gen_planner, p, t, m, v))
            self._join = jax.jit(planner_steps.join_branches)
        self._nulls: dict = {}  # the unconditional prefix cache per (text length, BEV feature) shape
        window, end_id = self.window, self.ids["end"]

        def sample(logits, bias, active, allow_end, forced, use_forced, key, step_index, temperature):
            key = jax.random.fold_in(key, step_index)
            token = sample_tokens(mask_end(logits + bias, end_id, allow_end), key, temperature, top_k, greedy)
            token = jnp.where(use_forced, forced, token)
            return token, active & (token != end_id)

        def decode(vq_vars, dec, token, new_map, emit):
            return decoder_steps.decode_next(vq, vq_vars, dec, jnp.minimum(token, end_id - 1), new_map, emit,
                                             window, uses_maps, self.no_stream)

        self._start = jax.jit(start)
        self._feed = jax.jit(feed, donate_argnums=(1,))
        self._sample = jax.jit(sample)
        self._decode = jax.jit(decode, donate_argnums=(1,))
        self._dec0 = decoder_steps.initial_state(vq, self.tokenizer_vars, self.batch, self.window, int(models.grid),
                                                 uses_maps)
        self._mean = np.asarray(models.stats.mean, np.float64)
        self._std = np.asarray(models.stats.std, np.float64)
        # Once a token is sampled, decoding it and feeding it to the planner are independent; on a CPU
        # each is a chain of matrix-vector products bound by memory bandwidth and XLA runs one
        # program's ops one after another, so decoding on this loop's own thread meanwhile overlaps
        # the two (the results are the same). The thread ends with the loop.
        self._pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="scemos-decoder")
        weakref.finalize(self, self._pool.shutdown, wait=False)

    def _decode_ready(self, dec, token, new_map, emit):
        """The decoder's step, finished on the calling (pool) thread so that it overlaps the planner's."""
        return jax.block_until_ready(self._decode(self.tokenizer_vars, dec, token, new_map, emit))

    def _prefix(self, text: np.ndarray, text_mask: np.ndarray, feats: jax.Array, goal: np.ndarray | None) -> dict:
        """The planner state after [text | BEV (| goal)]: conditional rows, then the shared unconditional ones."""
        text, text_mask = planner_steps.trim_text(text, text_mask)
        state = self._start(self.gen_params, text, text_mask, feats, goal)
        if self.no_cache or not self.sampling.guided:
            return state
        shape = (text.shape, feats.shape)
        if shape not in self._nulls:
            self._nulls[shape] = self._null(self.gen_params, text, text_mask, feats)
        return self._join(state["cache"], self._nulls[shape])

    # ------------------------------------------------------------------ host loop

    def run(self, request: Request, sensors: Sensors, forcing: Forcing | None = None, *,
            progress: bool = False) -> LoopResult:
        """Generate `request` (B motions, one loop) reading the scene through `sensors`."""
        b, n = self.batch, int(request.n_tokens)
        forcing = forcing or Forcing()
        self._check(request, forcing)
        st = _Progress(pose=np.concatenate([np.asarray(request.starts, np.float64),
                                            np.asarray(request.yaws, np.float64)[:, None]], axis=1),
                       pending=np.zeros((b, 3)), dec=jax.tree_util.tree_map(jnp.copy, self._dec0),  # the step donates it
                       used=np.zeros(b, np.int64), **{f: [[] for _ in range(b)] for f in _PER_MOTION})
        timing = dict.fromkeys(("token_loop_s", "heightmap_s", "bev_render_s", "bev_encode_s"), 0.0)
        key = jax.random.PRNGKey(int(request.seed))
        bar = tqdm(total=n, desc="generate (token steps)", disable=not progress, leave=False)
        k_instr = len(request.texts)
        for k, (text, text_mask) in enumerate(request.texts):
            budget = st.used + -(-(n - st.used) // (k_instr - k))  # an even share of what is left
            instr_used = np.zeros(b, np.int64)
            ended = np.zeros(b, bool)
            st.settled = np.zeros(b, np.int64)
            first_frame = st.used * self.fpt
            while (~ended & (st.used < budget)).any():
                logits, pstate = self._capture(st, request, sensors, text, text_mask, ended | (st.used >= budget), timing)
                for _ in range(self.bev_every):
                    active = ~ended & (st.used < budget)
                    if not active.any():
                        break
                    allow_end = np.full(b, bool(request.stop_at_end)) & (instr_used >= 1)
                    logits, pstate, emit = self._step(st, logits, pstate, active, allow_end, key, request, sensors,
                                                      forcing, timing)
                    ended |= active & ~emit
                    instr_used += emit
                    bar.update(1)
            for i in range(b):
                st.spans[i].append((int(first_frame[i]), int(st.used[i] * self.fpt)))
        bar.close()
        g = int(self.m.grid)
        return LoopResult([np.concatenate(f, axis=0) if f else np.zeros((0, FEATURE_DIM)) for f in st.feats],
                          [np.asarray(h, np.int32) for h in st.history],
                          [np.asarray(x, np.float32).reshape(-1, g, g) for x in st.maps],
                          [np.asarray(x, np.float64).reshape(-1, 3) for x in st.map_poses], st.spans, timing,
                          [np.asarray(x, np.float64).reshape(-1, 2) for x in st.goals],
                          [np.asarray(x, np.int64) for x in st.goal_tokens])

    def _check(self, request: Request, forcing: Forcing) -> None:
        b, n = self.batch, int(request.n_tokens)
        if not request.texts:
            raise ScemosError("generation needs at least one text instruction")
        if np.shape(request.starts) != (b, 2) or np.shape(request.yaws) != (b,):
            raise ScemosError(f"starts must be ({b}, 2) and yaws ({b},), got {np.shape(request.starts)}, "
                              f"{np.shape(request.yaws)}")
        for name, a in (("map_poses", forcing.map_poses), ("forced tokens", forcing.tokens)):
            if a is not None and (np.shape(a)[0] != b or np.shape(a)[1] < n):
                raise ScemosError(f"{name} must cover {b} motions x {n} tokens, got {np.shape(a)}")
        if request.steer and (not self.goal_input or self.m.code_motion is None):
            raise ScemosError("goal steering needs a planner with a goal input (model.goal_input) and the "
                              "tokenizer's code motion table (its tokens, or an export that carries it); use steer 0")
        if static_key(request.sampling) != static_key(self.sampling):
            raise ScemosError("this loop was compiled for other static sampling choices (guidance, greedy, top_k)")

    def _capture(self, st: _Progress, request: Request, sensors: Sensors, text, text_mask, done: np.ndarray,
                 timing: dict):
        """A BEV capture at every motion's current pose: render, encode, the goal, the prefix and the
        context tokens into the planner's cache. Returns the logits of the next token and the cache."""
        t0 = time.perf_counter()
        images = np.stack([sensors.render_bev(i, st.pose[i, :2], st.pose[i, 2]) for i in range(self.batch)])
        t1 = time.perf_counter()
        bev = sensors.encode_bev(images) if sensors.encode_bev is not None else images
        goal = None
        if self.goal_input:  # in the frame of the pose this BEV was captured at (closed loop)
            targets = request.goal_targets
            estimate = (None if targets is not None else
                        np.asarray(self._locate(self.planner_params, text, text_mask, bev))[:, :2])
            goal, world = goals.capture_goal(st.pose, targets, estimate)
            st.goal_world = world if st.goal_world is None else np.where(done[:, None], st.goal_world, world)
            toward = world
            if request.steer and request.approach and sensors.heights is not None:
                maps = sensors.heights.sample(world, np.zeros(self.batch))
                toward = steering.approach_point(world, maps, sensors.heights.offsets)
            st.steer_world = toward if st.steer_world is None else np.where(done[:, None], st.steer_world, toward)
            for i in np.flatnonzero(~done):
                st.goals[i].append(world[i])
                st.goal_tokens[i].append(int(st.used[i]))
        pstate = self._prefix(text, text_mask, self._bev(self.planner_params, bev), goal)
        # One context length for the batch: the shortest history among the motions still generating,
        # so a motion that ended early does not cut the context of the others (its rows are discarded).
        live = [h for h, d in zip(st.history, done) if not d] or st.history
        n_ctx = min(self.context, min(len(h) for h in live))
        bos = self.ids["bos"]
        head = (np.array([([bos] * n_ctx + list(h))[-n_ctx:] for h in st.history], np.int32) if n_ctx
                else np.full((self.batch, 1), bos, np.int32))
        scale = jnp.float32(request.sampling.cfg_scale)
        for j in range(head.shape[1]):
            logits, pstate = self._feed(self.gen_params, pstate, jnp.asarray(head[:, j]), scale)
        jax.block_until_ready(logits)
        timing["bev_render_s"] += t1 - t0
        timing["bev_encode_s"] += time.perf_counter() - t1
        return logits, pstate

    def _arrived(self, st: _Progress, maps: np.ndarray, request: Request, forcing: Forcing) -> np.ndarray:
        """(B,) bool: motions settled on the raised goal steering led them to for SETTLE_TOKENS tokens
        running (steering.settled), read off their last token and the height map `maps` (B, g, g) at
        their current pose; counts the run in `st.settled`."""
        # Only steering with an approach point sets a steer target apart from the goal (`raised`).
        if not request.settle or st.steer_world is None or st.last_si is None or forcing.map_poses is not None:
            return np.zeros(self.batch, bool)
        raised = np.hypot(*(st.steer_world - st.goal_world).T) > 0.0
        now = (st.used > 0) & steering.settled(st.last_si, steering.surface_under(maps), st.pose, st.goal_world, raised)
        st.settled = np.where(now, st.settled + 1, 0)
        return st.settled >= steering.SETTLE_TOKENS

    def _step(self, st: _Progress, logits, pstate, active, allow_end, key, request: Request, sensors: Sensors,
              forcing: Forcing, timing: dict):
        """One token for every active motion: map, sample, decode (on the pool thread) while the planner
        is fed, integrate the root. Returns the next logits, the cache and which motions emitted."""
        b, g, n = self.batch, int(self.m.grid), int(request.n_tokens)
        t0 = time.perf_counter()
        row = np.minimum(st.used, n - 1)
        at = st.pose if forcing.map_poses is None else np.asarray(forcing.map_poses)[np.arange(b), row]
        new_map = (sensors.heights.sample(at[:, :2], at[:, 2]) if sensors.heights is not None
                   else np.zeros((b, g, g), np.float32))
        t1 = time.perf_counter()
        if forcing.tokens is not None:
            forced, use_forced = np.asarray(forcing.tokens)[np.arange(b), row].astype(np.int32), np.ones(b, bool)
        else:
            forced, use_forced = np.zeros(b, np.int32), np.zeros(b, bool)
            arrived = self._arrived(st, new_map, request, forcing) & allow_end & active
            forced, use_forced = np.where(arrived, self.ids["end"], forced).astype(np.int32), arrived
        bias = (steering.logit_bias(st.pose, steering.lead(st.pose, st.goal_world, st.steer_world), self.m.code_motion,
                                    request.steer, self.fpt / self.m.fps, also_near=st.goal_world)
                if request.steer else np.zeros(logits.shape, np.float32))
        token, emit = self._sample(logits, bias, active, allow_end, forced, use_forced, key, np.int32(st.step_index),
                                   jnp.float32(request.sampling.temperature))
        decoded = self._pool.submit(self._decode_ready, st.dec, token, new_map, emit)
        logits, pstate = self._feed(self.gen_params, pstate, token, jnp.float32(request.sampling.cfg_scale))
        frames, st.dec = decoded.result()
        token, frames, emit = jax.device_get((token, frames, emit))
        frames = frames.astype(np.float64)
        st.step_index += 1
        si = frames * self._std + self._mean
        new_pose, new_pending = integrate(st.pose, st.pending, si, self.m.fps)
        for i in np.flatnonzero(emit):
            st.history[i].append(int(token[i]))
            st.feats[i].append(frames[i])
            st.maps[i].append(new_map[i])
            st.map_poses[i].append(at[i].copy())
        st.pose = np.where(emit[:, None], new_pose, st.pose)
        st.pending = np.where(emit[:, None], new_pending, st.pending)
        st.last_si = si if st.last_si is None else np.where(emit[:, None, None], si, st.last_si)
        st.used += emit
        timing["heightmap_s"] += t1 - t0
        timing["token_loop_s"] += time.perf_counter() - t1
        return logits, pstate, emit


_PER_MOTION = ("history", "feats", "maps", "map_poses", "spans", "goals", "goal_tokens")  # one list per motion
