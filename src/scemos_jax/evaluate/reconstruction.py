"""Table 2: how well each trained tokenizer reconstructs the test split (MPJPE, MPJVE, penetration).

Reads the tokenizer's stored reconstructions (`scemos tokenize`: each window decoded with the
height maps of the true root, as in training), turns them and the ground-truth features into world
joints with the sequence's stored origin, and compares them frame by frame at the model rate.
"""

from __future__ import annotations

import numpy as np

from scemos_jax.evaluate import metrics


def reconstruction_row(tokenizer_config, tokenizer_dir: str, scene_sdf, split: str = "test") -> dict:
    """{mpjpe_mm, mpjve_mm, penetration_mean_cm, penetration_max_cm, sequences, frames} of one tokenizer.

    scene_sdf(scene_id) -> a signed distance function of that scene (cached by the caller).
    """
    from scemos_jax.data import cache
    from scemos_jax.data.tokens import TokenStore, tokens_dir
    from scemos_jax.motion import MotionOrigin, joints_from_features

    motion = cache.MotionCache(cache.part_dir(tokenizer_config, "motion"))
    tokens = TokenStore(tokens_dir(tokenizer_dir))
    mean, std = np.asarray(motion.stats.mean, np.float64), np.asarray(motion.stats.std, np.float64)
    preds, trues, sdfs = [], [], []
    for i in motion.indices(split):
        s = motion.sequences[i]
        n = int(s["length"])
        if n < 2 or s["id"] not in tokens.by_id:
            continue
        start = tokens.frame_rows(s["id"])
        recon = np.asarray(tokens.recon[start:start + n], np.float64) * std + mean
        origin = MotionOrigin(*(np.float64(v) for v in s["origin"]))
        truth = np.asarray(motion.features[motion.rows(i)], np.float64)
        preds.append(np.asarray(joints_from_features(recon, origin, motion.fps)))
        trues.append(np.asarray(joints_from_features(truth, origin, motion.fps)))
        sdfs.append(scene_sdf(s["scene_id"]))
    if not preds:
        return {"mpjpe_mm": None, "mpjve_mm": None, "penetration_mean_cm": None, "penetration_max_cm": None,
                "sequences": 0, "frames": 0}
    p_all, t_all = np.concatenate(preds), np.concatenate(trues)
    # MPJVE per sequence (no velocity across sequence joins), weighted by its frame pairs.
    pairs = np.array([len(p) - 1 for p in preds], np.float64)
    mpjve = float(np.sum([metrics.mpjve_mm(p, t) * w for p, t, w in zip(preds, trues, pairs)]) / pairs.sum())
    pen_mean, pen_max = metrics.penetration_cm(preds, sdfs)
    return {"mpjpe_mm": metrics.mpjpe_mm(p_all, t_all), "mpjve_mm": mpjve, "penetration_mean_cm": pen_mean,
            "penetration_max_cm": pen_max, "sequences": len(preds), "frames": int(len(p_all))}
