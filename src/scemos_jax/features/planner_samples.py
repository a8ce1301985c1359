"""Instruction-aligned planner samples: an annotation's tokens (at most one window) then END, with
the sequence's preceding tokens as context, as fixed-length (inputs, targets, loss mask) rows.

An annotation over capture frames [start, end) covers model frames [round(start·r), round(end·r))
(r = model fps / capture fps) and tokens [⌊f0/4⌋, ⌈f1/4⌉) of its sequence. A span longer than a
window is cut into window-sized chunks; only the last chunk ends with END (the motion goes on
after the others), and each later chunk sees the earlier ones as context.

Row layout (vocabulary of models/planner.py: codes 0..K−1, END = K, PAD = K+1, BOS = K+2):
  seq     = (context codes, up to L − 1 − window of them, or [BOS] when there are none) + span (+ END)
  tokens  = seq[:-1] padded with PAD to L;   targets = seq[1:] padded with PAD
  loss_mask = 1 where the target is a span code or END (never on context or padding).

Training draws (`draw_chunk`): with probability p_inner_start the chunk starts at a token drawn
uniformly inside its annotation (the earlier tokens become context), and with probability p_bos the
context is dropped so the row starts from BOS, as every generation does. The goal target of a chunk
(`span_goal`) is where its annotation ends, in the body frame of the chunk start.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from scemos_jax.errors import ScemosError
from scemos_jax.motion.trajectory import body_from_world
from scemos_jax.features.windows import model_frame_of

NAVIGATION_METRES = 1.0  # a span with a target whose root moves farther than this is navigation


@dataclasses.dataclass(frozen=True)
class Span:
    """Tokens [start, end) of one sequence; `ends`: the span closes its annotation (END follows)."""

    start: int
    end: int
    ends: bool


def special_ids(codebook_size: int) -> dict[str, int]:
    """{"end": K, "pad": K+1, "bos": K+2}, as models/planner.py numbers them."""
    k = int(codebook_size)
    return {"end": k, "pad": k + 1, "bos": k + 2}


def annotation_tokens(start: int, end: int, src_fps: float, model_fps: float, frames_per_token: int,
                      num_tokens: int) -> tuple[int, int]:
    """Token range [t0, t1) (clamped to the sequence) of capture frames [start, end)."""
    f0, f1 = (int(v) for v in model_frame_of([start, end], src_fps, model_fps))
    t0 = max(0, f0 // frames_per_token)
    t1 = min(int(num_tokens), -(-f1 // frames_per_token))
    return t0, t1


def split_span(t0: int, t1: int, window_tokens: int) -> list[Span]:
    """[t0, t1) cut into chunks of at most `window_tokens`; the last one ends the annotation."""
    starts = list(range(t0, t1, window_tokens))
    return [Span(s, min(s + window_tokens, t1), s + window_tokens >= t1) for s in starts]


def draw_chunk(chunk: Span, t0: int, t1: int, window_tokens: int, p_inner_start: float,
               rng: np.random.Generator) -> Span:
    """`chunk` of annotation tokens [t0, t1), or with p_inner_start one that starts uniformly inside it."""
    if t1 - t0 < 2 or not rng.random() < p_inner_start:
        return chunk
    s = int(rng.integers(t0 + 1, t1))
    return Span(s, min(s + window_tokens, t1), s + window_tokens >= t1)


def span_goal(root: np.ndarray, start_frame: int, end_frame: int, fps: float) -> np.ndarray:
    """(3,) float32 (left m, forward m, seconds): root (N, 3) (x, z, yaw) at `end_frame` in the body
    frame of `start_frame` (the (left, forward) convention of motion/trajectory.py), and the time between."""
    end_frame = min(int(end_frame), len(root) - 1)
    left, forward = body_from_world(np.asarray(root[start_frame:start_frame + 1], np.float64),
                                    np.asarray(root[end_frame:end_frame + 1, :2], np.float64))[0]
    return np.array([left, forward, (end_frame - start_frame) / float(fps)], np.float32)


def is_navigation(root: np.ndarray, start_frame: int, end_frame: int, has_target: bool) -> bool:
    """A span toward a target whose root moves more than NAVIGATION_METRES (root (N, 3) x, z, yaw)."""
    end_frame = min(int(end_frame), len(root) - 1)
    moved = np.hypot(*(np.asarray(root[end_frame, :2], np.float64) - root[start_frame, :2]))
    return bool(has_target) and moved > NAVIGATION_METRES


def planner_row(codes: np.ndarray, span: Span, seq_len: int, window_tokens: int,
                codebook_size: int, bos: bool = False) -> dict[str, np.ndarray]:
    """{"tokens", "targets"} (L,) int32 and {"loss_mask"} (L,) float32 of one span of `codes` (N,);
    `bos`: no context (the row starts from BOS whatever precedes the span)."""
    if seq_len < window_tokens + 2:
        raise ScemosError(f"data.sequence_tokens={seq_len} must be at least a window of tokens "
                          f"({window_tokens}) + 2 (a BOS or context token and END)")
    ids = special_ids(codebook_size)
    context_max = seq_len - 1 - window_tokens
    context = [] if bos else [int(c) for c in codes[max(0, span.start - context_max):span.start]]
    head = context if context else [ids["bos"]]
    body = [int(c) for c in codes[span.start:span.end]] + ([ids["end"]] if span.ends else [])
    seq = head + body
    n = len(seq) - 1
    tokens = np.full((seq_len,), ids["pad"], np.int32)
    targets = np.full((seq_len,), ids["pad"], np.int32)
    loss_mask = np.zeros((seq_len,), np.float32)
    tokens[:n] = seq[:-1]
    targets[:n] = seq[1:]
    loss_mask[len(head) - 1:n] = 1.0  # targets from the first span code on
    return {"tokens": tokens, "targets": targets, "loss_mask": loss_mask}
