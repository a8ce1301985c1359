"""The recursive inference loop, B motions advancing together.

Per instruction k and per chunk of at most `bev_every` tokens (the planner config's data.bev_stride):
  1. BEV: render each motion's scene at its CURRENT root and heading (the configured view: the
     corner view by Mitsuba, or the overhead view cast with Embree), so no chunk reads a stale one; encode it
     (the planner's BEV CNN, or DINOv2 features), and run the condition prefix [text_k | BEV] once
     into the planner's key/value cache (2B rows with guidance: conditional and both-dropped).
  2. Context: feed the motion's last `context_tokens` tokens (the same count for the whole batch:
     the smallest history in it), or BOS when there are none, so the plan goes on where it was.
  3. Tokens, three jitted functions each (sample, then decode on a second thread while the planner
     is fed):
       a. height map (B, g, g) sampled by Embree at the current root (the last frame of the
          previous token; token 0: the start) -- one call for all B roots;
       b. sample token t from the guided logits (greedy / temperature / top-k; END allowed after
          the instruction's first token when `stop_at_end`);
       c. write (token, map) into the decoder window (W tokens; once full it slides by one) and
          decode token t's 4 frames (B, 4, 263): by the streaming causal decoder while the window
          has room, by decoding the whole window once it slides (`decoder_steps.py`);
       d. feed the token to the planner (cache) -> the logits of token t+1.
     On the host the 4 frames are denormalised and the root integrated (float64, the arithmetic
     of motion.trajectory) to the last frame of token t: the next map is sampled there.
  END (or the instruction's share of the frame budget) closes an instruction; the next one
  starts at step 1 with its own text and the tokens so far as context.
After the loop the refiner's root velocities replace the decoded ones (`api.py`).

A goal-input planner (model.goal_input) also gets, at every BEV capture, a goal in the body frame
of the current pose (generate/goals.py): its goal head's reading of that capture's BEV and text, or
the world target of `goal_targets` (B, 2) (the oracle row); the conditional rows carry it, the
unconditional rows drop it with the BEV. Each capture's goal is recorded in world (x, z).

Evaluation ablations only: `map_poses` (B, N, 3) samples token t's map at given (x, z, yaw) poses
(ground-truth geometry) instead of the generated root; `forced_tokens` (B, N) replaces the planner's
samples (teacher forcing). Shapes under jit are fixed per (batch, models), so no token recompiles.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from scemos_jax.errors import ScemosError
from scemos_jax.generate import decoder_steps, goals, planner_steps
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


def integrate(pose: np.ndarray, pending: np.ndarray, frames: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Advance (x, z, yaw) pose (B, 3) over the pending velocity (B, 3) and frames[:, :-1]; returns the
    pose at the last frame and that frame's velocity (the next pending). frames: (B, F, 263) SI units.

    The root integration of `motion.trajectory.decode_host`, resumed token by token from `pose`.
    """
    vel = np.concatenate([pending[:, None], frames[:, :, :3]], axis=1).astype(np.float64)  # (B, F+1, 3)
    origin = MotionOrigin(x=pose[:, 0], z=pose[:, 1], yaw=pose[:, 2])
    yaw, xz = decode_host(vel[..., 0], vel[..., 1:3], origin, fps)  # state F: after all velocities but the last
    return np.stack([xz[:, -1, 0], xz[:, -1, 1], yaw[:, -1]], axis=1), vel[:, -1]


@functools.lru_cache(maxsize=1)
def _decoder_thread() -> concurrent.futures.ThreadPoolExecutor:
    """One worker thread for every loop's decoder steps. Once a token is sampled, decoding it and
    feeding it to the planner are independent; on a CPU each is a chain of matrix-vector products
    bound by memory bandwidth, and XLA runs one program's ops one after another, so running the
    decoder on this thread meanwhile overlaps the two (the results are the same)."""
    return concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="scemos-decoder")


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
        planner, vq = models.planner, models.vqvae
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
        self.planner_params, self.vqvae_vars = jax.device_put((models.planner_params, models.vqvae_vars))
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

        def sample(logits, active, allow_end, forced, use_forced, key, step_index, temperature):
            key = jax.random.fold_in(key, step_index)
            token = sample_tokens(mask_end(logits, end_id, allow_end), key, temperature, top_k, greedy)
            token = jnp.where(use_forced, forced, token)
            return token, active & (token != end_id)

        def decode(vq_vars, dec, token, new_map, emit):
            return decoder_steps.decode_next(vq, vq_vars, dec, jnp.minimum(token, end_id - 1), new_map, emit,
                                             window, uses_maps, self.no_stream)

        self._start = jax.jit(start)
        self._feed = jax.jit(feed, donate_argnums=(1,))
        self._sample = jax.jit(sample)
        self._decode = jax.jit(decode, donate_argnums=(1,))
        self._dec0 = decoder_steps.initial_state(vq, self.vqvae_vars, self.batch, self.window, int(models.grid),
                                                 uses_maps)

    def _decode_ready(self, dec, token, new_map, emit):
        """The decoder's step, finished on the calling (pool) thread so that it overlaps the planner's."""
        return jax.block_until_ready(self._decode(self.vqvae_vars, dec, token, new_map, emit))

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

    def run(self, *, texts: list, heights: Any, render_bev: Callable, encode_bev: Callable | None,
            starts: np.ndarray, yaws: np.ndarray, n_tokens: int, seed: int, sampling: Sampling,
            stop_at_end: bool = True,
            map_poses: np.ndarray | None = None, forced_tokens: np.ndarray | None = None,
            goal_targets: np.ndarray | None = None, progress: bool = False) -> LoopResult:
        """texts: K instructions of B strings each, already encoded: list of (features (B, Lt, D),
        mask (B, Lt)); heights: `.sample(xz (B,2), yaw (B,)) -> (B, g, g)`; render_bev(b, xz, yaw) ->
        uint8 image; encode_bev: images (B, S, S, 3) -> (B, 49, D) or None (the planner's own CNN);
        starts (B, 2) metres, yaws (B,) radians; n_tokens: the token budget per motion; goal_targets:
        (B, 2) world (x, z) goals for a goal-input planner (None: its goal head's estimates)."""
        m, b, g = self.m, self.batch, int(self.m.grid)
        k_instr = len(texts)
        if k_instr == 0:
            raise ScemosError("generation needs at least one text instruction")
        if np.shape(starts) != (b, 2) or np.shape(yaws) != (b,):
            raise ScemosError(f"starts must be ({b}, 2) and yaws ({b},), got {np.shape(starts)}, {np.shape(yaws)}")
        for name, a in (("map_poses", map_poses), ("forced_tokens", forced_tokens)):
            if a is not None and (np.shape(a)[0] != b or np.shape(a)[1] < n_tokens):
                raise ScemosError(f"{name} must cover {b} motions x {n_tokens} tokens, got {np.shape(a)}")
        timing = dict.fromkeys(("token_loop_s", "heightmap_s", "bev_render_s", "bev_encode_s"), 0.0)
        mean, std = np.asarray(m.stats.mean, np.float64), np.asarray(m.stats.std, np.float64)
        if static_key(sampling) != static_key(self.sampling):
            raise ScemosError("this loop was compiled for other static sampling choices (guidance, greedy, top_k)")
        scale = jnp.float32(sampling.cfg_scale)
        temperature = jnp.float32(sampling.temperature)
        key = jax.random.PRNGKey(int(seed))
        pose = np.concatenate([np.asarray(starts, np.float64), np.asarray(yaws, np.float64)[:, None]], axis=1)
        pending = np.zeros((b, 3))
        dec = jax.tree_util.tree_map(jnp.copy, self._dec0)  # the step donates it
        history = [[] for _ in range(b)]
        feats = [[] for _ in range(b)]
        seen_maps = [[] for _ in range(b)]
        seen_poses = [[] for _ in range(b)]
        spans = [[] for _ in range(b)]
        seen_goals, goal_tokens = [[] for _ in range(b)], [[] for _ in range(b)]
        used = np.zeros(b, np.int64)
        no_force = np.zeros(b, bool)
        step_index = 0
        bar = tqdm(total=n_tokens, desc="generate (token steps)", disable=not progress, leave=False)
        for k, (text, text_mask) in enumerate(texts):
            budget = used + -(-(n_tokens - used) // (k_instr - k))  # an even share of what is left
            instr_used = np.zeros(b, np.int64)
            ended = np.zeros(b, bool)
            first_frame = used * self.fpt
            while True:
                active = ~ended & (used < budget)
                if not active.any():
                    break
                t0 = time.perf_counter()
                images = np.stack([render_bev(i, pose[i, :2], pose[i, 2]) for i in range(b)])
                t1 = time.perf_counter()
                bev = encode_bev(images) if encode_bev is not None else images
                goal = None
                if self.goal_input:  # in the frame of the pose this BEV was captured at (closed loop)
                    estimate = (None if goal_targets is not None else
                                np.asarray(self._locate(self.planner_params, text, text_mask, bev))[:, :2])
                    goal, world = goals.capture_goal(pose, goal_targets, estimate)
                    for i in np.flatnonzero(active):
                        seen_goals[i].append(world[i])
                        goal_tokens[i].append(int(used[i]))
                pstate = self._prefix(text, text_mask, self._bev(self.planner_params, bev), goal)
                n_ctx = min(self.context, min(len(h) for h in history))
                head = (np.array([h[-n_ctx:] for h in history], np.int32) if n_ctx
                        else np.full((b, 1), self.ids["bos"], np.int32))
                for j in range(head.shape[1]):
                    logits, pstate = self._feed(self.gen_params, pstate, jnp.asarray(head[:, j]), scale)
                jax.block_until_ready(logits)
                t2 = time.perf_counter()
                timing["bev_render_s"] += t1 - t0
                timing["bev_encode_s"] += t2 - t1
                for _ in range(self.bev_every):
                    active = ~ended & (used < budget)
                    if not active.any():
                        break
                    t0 = time.perf_counter()
                    if map_poses is not None:
                        at = np.asarray(map_poses)[np.arange(b), np.minimum(used, n_tokens - 1)]
                    else:
                        at = pose
                    new_map = heights.sample(at[:, :2], at[:, 2]) if heights is not None else np.zeros((b, g, g), np.float32)
                    t1 = time.perf_counter()
                    if forced_tokens is not None:
                        forced = np.asarray(forced_tokens)[np.arange(b), np.minimum(used, n_tokens - 1)].astype(np.int32)
                        use_forced = np.ones(b, bool)
                    else:
                        forced, use_forced = np.zeros(b, np.int32), no_force
                    allow_end = np.full(b, bool(stop_at_end)) & (instr_used >= 1)
                    token, emit = self._sample(logits, active, allow_end, forced, use_forced, key,
                                               np.int32(step_index), temperature)
                    decoded = _decoder_thread().submit(self._decode_ready, dec, token, new_map, emit)
                    logits, pstate = self._feed(self.gen_params, pstate, token, scale)
                    frames, dec = decoded.result()
                    token, frames, emit = jax.device_get((token, frames, emit))
                    frames = frames.astype(np.float64)
                    step_index += 1
                    si = frames * std + mean
                    new_pose, new_pending = integrate(pose, pending, si, m.fps)
                    for i in np.flatnonzero(emit):
                        history[i].append(int(token[i]))
                        feats[i].append(frames[i])
                        seen_maps[i].append(new_map[i])
                        seen_poses[i].append(at[i].copy())
                    pose = np.where(emit[:, None], new_pose, pose)
                    pending = np.where(emit[:, None], new_pending, pending)
                    ended |= active & ~emit
                    used += emit
                    instr_used += emit
                    bar.update(1)
                    t2 = time.perf_counter()
                    timing["heightmap_s"] += t1 - t0
                    timing["token_loop_s"] += t2 - t1
            for i in range(b):
                spans[i].append((int(first_frame[i]), int(used[i] * self.fpt)))
        bar.close()
        feature_list = [np.concatenate(f, axis=0) if f else np.zeros((0, FEATURE_DIM)) for f in feats]
        return LoopResult(feature_list, [np.asarray(h, np.int32) for h in history],
                          [np.asarray(x, np.float32).reshape(-1, g, g) for x in seen_maps],
                          [np.asarray(x, np.float64).reshape(-1, 3) for x in seen_poses], spans, timing,
                          [np.asarray(x, np.float64).reshape(-1, 2) for x in seen_goals],
                          [np.asarray(x, np.int64) for x in goal_tokens])
