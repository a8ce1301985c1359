"""Table 2: how well each trained tokenizer reconstructs the test split (MPJPE, MPJVE, penetration).

Reads the tokenizer's stored reconstructions (`scemos tokenize`: each window decoded with the
height maps of the true root, as in training) and compares them with the ground truth window by
window, as the tokenizer works: each sequence is cut into consecutive windows of
`config.data.window` model frames, and both the reconstructed and the true features of a window are
turned into world joints from the TRUE root (x, z, yaw) at the window's first frame. Integrating a
whole 40-second sequence from its first frame instead would measure the drift of the integrated
trajectory, not the tokenizer's reconstruction.
"""

from __future__ import annotations

import numpy as np

from scemos_jax.evaluate import metrics


def reconstruction_row(tokenizer_config, tokenizer_dir: str, scene_sdf, split: str = "test",
                       which: str = "latest") -> dict:
    """{mpjpe_mm, mpjve_mm, penetration_mean_cm, penetration_max_cm, mpjpe_local_mm, root_drift_mm,
    windows, frames} of one tokenizer (the reconstructions of its `which` checkpoint: "latest" | "best").

    scene_sdf(scene_id) -> a signed distance function of that scene (cached by the caller).
    """
    from scemos_jax.features import cache
    from scemos_jax.features.token_store import TokenStore
    from scemos_jax.train.tokens import tokens_dir
    from scemos_jax.motion import MotionOrigin, joints_from_features, trajectory_from_features

    motion = cache.MotionCache(cache.part_dir(tokenizer_config, "motion"))
    window = int(tokenizer_config.data.window)
    tokens = TokenStore(tokens_dir(tokenizer_dir, which=which))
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
        yaw, root = trajectory_from_features(truth, origin, motion.fps)
        for k in range(0, n - 1, window):
            start_k = MotionOrigin(np.float64(root[k, 0]), np.float64(root[k, 2]), np.float64(yaw[k]))
            preds.append(np.asarray(joints_from_features(recon[k:k + window], start_k, motion.fps)))
            trues.append(np.asarray(joints_from_features(truth[k:k + window], start_k, motion.fps)))
            sdfs.append(scene_sdf(s["scene_id"]))
    if not preds:
        return {"mpjpe_mm": None, "mpjve_mm": None, "penetration_mean_cm": None, "penetration_max_cm": None,
                "mpjpe_local_mm": None, "root_drift_mm": None, "windows": 0, "frames": 0}
    p_all, t_all = np.concatenate(preds), np.concatenate(trues)
    # MPJVE per window (no velocity across window joins), weighted by its frame pairs.
    pairs = np.array([len(p) - 1 for p in preds], np.float64)
    mpjve = float(np.sum([metrics.mpjve_mm(p, t) * w for p, t, w in zip(preds, trues, pairs)]) / pairs.sum())
    pen_mean, pen_max = metrics.penetration_cm(preds, sdfs)
    return {"mpjpe_mm": metrics.mpjpe_mm(p_all, t_all), "mpjve_mm": mpjve, "penetration_mean_cm": pen_mean,
            "penetration_max_cm": pen_max, "mpjpe_local_mm": metrics.mpjpe_local_mm(p_all, t_all),
            "root_drift_mm": metrics.root_drift_mm(p_all, t_all), "windows": len(preds), "frames": int(len(p_all))}
