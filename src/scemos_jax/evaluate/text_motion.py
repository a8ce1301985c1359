"""The text-to-motion metric set (R-precision, MM-Dist, MultiModality) on evaluator embeddings.

The protocol of the text-to-motion literature (HumanML3D and the methods evaluated on it): motion
and text embeddings of the contrastive evaluator, Euclidean distances between them. Definitions
and units: docs/metrics.md. Pure numpy; every random choice takes an explicit seed.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

R_PRECISION_POOL = 32  # one motion's own text among 31 others, as in the literature
TOP_K = (1, 2, 3)
MULTIMODALITY_PAIRS = 10  # pairs of motions per text


def _pair_embeddings(motion: np.ndarray, text: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m, t = np.asarray(motion, np.float64), np.asarray(text, np.float64)
    if m.ndim != 2 or m.shape != t.shape:
        raise ValueError(f"need paired (N, D) motion and text embeddings, got {m.shape} and {t.shape}")
    return m, t


def r_precision(motion: np.ndarray, text: np.ndarray, pool: int = R_PRECISION_POOL, seed: int = 0,
                top_k: Sequence[int] = TOP_K) -> dict[str, float]:
    """Top-k retrieval accuracy of each motion's own text within shuffled pools of `pool` pairs.

    Pairs i are (motion[i], text[i]). They are shuffled (seeded) and cut into pools of `pool`
    (the remainder, when smaller, is dropped unless it is all there is); in a pool, a motion counts
    for top-k when its own text is among the k texts nearest to it. -> {"top1": ..., "top2": ..., "top3": ...}
    """
    m, t = _pair_embeddings(motion, text)
    n = len(m)
    if n < 2:
        raise ValueError("R-precision needs at least 2 pairs")
    size = min(int(pool), n)
    order = np.random.default_rng(seed).permutation(n)
    pools = [order[i:i + size] for i in range(0, n - size + 1, size)]
    hits = {k: 0 for k in top_k}
    counted = 0
    for idx in pools:
        d = np.linalg.norm(m[idx, None, :] - t[None, idx, :], axis=-1)  # (P, P): motion row, text column
        own = np.diag(d)
        rank = (d < own[:, None]).sum(axis=1)  # texts strictly nearer than the motion's own
        for k in top_k:
            hits[k] += int((rank < k).sum())
        counted += len(idx)
    return {f"top{k}": hits[k] / counted for k in top_k}


def mm_dist(motion: np.ndarray, text: np.ndarray) -> float:
    """Mean Euclidean distance between each motion's embedding and its own text's (lower is better)."""
    m, t = _pair_embeddings(motion, text)
    return float(np.linalg.norm(m - t, axis=-1).mean())


def multimodality(groups: Sequence[np.ndarray], pairs: int = MULTIMODALITY_PAIRS, seed: int = 0) -> float:
    """Mean distance between embeddings of motions generated from the same text.

    groups: one (S, D) array per text (S >= 2 samples: other seeds). Per text, `pairs` pairs of
    distinct samples are drawn (seeded); the result averages over all drawn pairs of all texts.
    """
    rng = np.random.default_rng(seed)
    dists = []
    for g in groups:
        g = np.asarray(g, np.float64)
        if g.ndim != 2 or len(g) < 2:
            continue
        first = rng.integers(0, len(g), size=pairs)
        second = (first + rng.integers(1, len(g), size=pairs)) % len(g)  # never a sample with itself
        dists.append(np.linalg.norm(g[first] - g[second], axis=-1))
    if not dists:
        raise ValueError("MultiModality needs at least one text with two or more generated motions")
    return float(np.concatenate(dists).mean())
