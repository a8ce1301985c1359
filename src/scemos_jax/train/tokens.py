"""`scemos tokenize`: encode every sequence with a trained tokenizer, store codes and reconstructions.

Each sequence (all splits, model rate, normalised) is padded at its end by repeating its last
feature frame to a multiple of 4 frames (n_tok = ⌈N/4⌉ tokens) and cut into 80-frame chunks at
0, 80, 160, …; the last chunk is shifted back to end at the padded end (a sequence shorter than a
window is edge-padded to 80 and its first n_tok tokens kept), so every chunk has the training
window's shape and one jitted function serves all. Each chunk keeps only the tokens no earlier
chunk produced. Reconstructions decode the chunk's codes with the per-token height maps (or voxels)
of the true root, as in training. Output layout: features/token_store.py.
`tokens_dir` names the folder of a checkpoint; `open_tokens` opens it for the planner and refiner.
"""

from __future__ import annotations

import os
import sys

import numpy as np
from tqdm import tqdm

from scemos_jax.errors import ScemosError
from scemos_jax.features import cache, chunked
from scemos_jax.features.loaders import SceneSensor
from scemos_jax.features.token_store import TOKENS_DIR, TokenStore, checkpoint_id
from scemos_jax.features.windows import token_map_frames
from scemos_jax.folder_safety import folder_lock
from scemos_jax.train.checkpoint import checkpoint_identity


def tokens_dir(workdir: str, step: int | None = None, digest: str | None = None, which: str = "latest") -> str:
    """W/tokens/<checkpoint id> of the given checkpoint (default: the newest, or with `which="best"`
    the best by validation loss)."""
    if step is None or digest is None:
        step, digest = checkpoint_identity(workdir, which)
    return os.path.join(os.path.abspath(workdir), TOKENS_DIR, checkpoint_id(step, digest))


def open_tokens(config, expect_motion_key: str | None = None) -> TokenStore:
    """The tokens of `config.tokenizer_workdir`'s newest checkpoint (its best one when the config
    has `tokenizer_checkpoint = "best"`), with clear errors when absent."""
    workdir = str(config.get("tokenizer_workdir", "") or "")
    if not workdir:
        raise ScemosError(f"the {config.get('task')} trains on a tokenizer's outputs: pass "
                          "--config.tokenizer_workdir=W_VQ (a trained VQ-VAE workdir)")
    which = str(config.get("tokenizer_checkpoint", "latest"))
    directory = tokens_dir(workdir, which=which)
    if not os.path.isfile(os.path.join(directory, "meta.json")):
        raise ScemosError(f"{workdir} has no tokens for its {which} checkpoint ({directory}); "
                          f"run: scemos tokenize --workdir {workdir} --checkpoint {which}")
    store = TokenStore(directory)
    if expect_motion_key is not None and store.meta["motion_key"] != expect_motion_key:
        raise ScemosError(f"{directory} was made from another dataset or frame rate (motion cache "
                          f"{store.meta['motion_key']}, this config reads {expect_motion_key}); "
                          f"run: scemos tokenize --workdir {workdir} --config.data.root=DATA")
    return store


def chunk_plan(num_frames: int, window: int, fpt: int) -> tuple[int, list[tuple[int, int, int]]]:
    """(n_tok, [(chunk start frame, first kept token, end kept token) in sequence token indices])."""
    n_tok = -(-int(num_frames) // fpt)
    padded, per = n_tok * fpt, window // fpt
    if padded <= window:
        return n_tok, [(0, 0, n_tok)]
    starts = list(range(0, padded - window + 1, window))
    if starts[-1] + window < padded:
        starts.append(padded - window)
    plan, done = [], 0
    for s in starts:
        first, last = s // fpt, s // fpt + per
        plan.append((s, done, last))
        done = last
    return n_tok, plan


def tokenize_workdir(workdir: str, overrides=(), batch: int = 16, progress: bool = True,
                     which: str = "latest") -> tuple[str, bool]:
    """Write W/tokens/<checkpoint id>/ of the newest checkpoint (`which="best"`: the best by validation
    loss); returns (directory, built) — built False when it was up to date."""
    from scemos_jax import configs

    workdir = os.path.abspath(workdir)
    config = configs.config_from_workdir(workdir)
    configs.apply_overrides(config, overrides)
    if str(config.get("task")) != "tokenizer":
        raise ScemosError(f"{workdir} trained a {config.get('task')!r}, not the tokenizer")
    cache.check_cache(config)
    step, digest = checkpoint_identity(workdir, which)
    out = tokens_dir(workdir, step, digest)
    if cache.is_complete(out):
        return out, False
    with folder_lock(out):  # one writer of these tokens; creates the folder
        if cache.is_complete(out):  # another process finished them while we looked
            return out, False
        _write_tokens(config, workdir, step, digest, out, batch, progress, which)
    return out, True


def _write_tokens(config, workdir: str, step: int, digest: str, out: str, batch: int, progress: bool,
                  which: str) -> None:
    import jax

    from scemos_jax.models.registry import build_model
    from scemos_jax.train.checkpoint import restore_model

    model = build_model("tokenizer", config)
    # Exactly the checkpoint the output folder is named after, its state checked against `digest`.
    _, variables = restore_model(workdir, expected_task="tokenizer", step=step, which=which)
    motion = cache.MotionCache(cache.part_dir(config, "motion"))
    window, fpt = int(config.data.window), int(config.data.frames_per_token)
    per = window // fpt
    sensor = None
    if config.scene.repr in ("heightmap", "voxel"):
        sensor = SceneSensor(str(config.data.root), str(config.scene.repr), int(config.scene.grid),
                             float(config.scene.radius), float(config.scene.ceiling_cut),
                             float(config.scene.get("voxel_height", 1.2)), None)

    @jax.jit
    def encode_decode(x, scene):
        codes, _ = model.apply(variables, x, method=model.encode)
        return codes, model.apply(variables, codes, scene, method=model.decode)

    mean, std = motion.stats.mean, motion.stats.std
    jobs, records, token_offset = [], [], 0
    for i, s in enumerate(motion.sequences):
        n_tok, plan = chunk_plan(int(s["length"]), window, fpt)
        records.append({"id": s["id"], "split": s["split"], "token_offset": token_offset, "num_tokens": n_tok,
                        "frame_offset": token_offset * fpt})
        jobs += [(i, start, keep0, keep1, token_offset) for start, keep0, keep1 in plan]
        token_offset += n_tok
    codes_all = np.zeros((token_offset,), np.int32)
    recon_all = np.zeros((token_offset * fpt, cache.layout.FEATURE_DIM), np.float32)
    bar = tqdm(total=len(jobs), desc="tokenize", unit="window", disable=not progress, file=sys.stderr)
    for b0 in range(0, len(jobs), batch):
        group = jobs[b0:b0 + batch]
        xs, scenes = [], []
        for i, start, _, _, _ in group:
            rows = motion.rows(i)
            n = rows.stop - rows.start
            take = np.minimum(np.arange(start, start + window), n - 1)  # edge padding past the end
            xs.append((np.asarray(motion.features[rows.start + take]) - mean) / std)
            if sensor is not None:
                frames = np.minimum(token_map_frames(start, per, fpt), n - 1)
                poses = np.asarray(motion.root[rows.start + frames])
                scenes.append(sensor.sense(motion.sequences[i]["scene_id"], poses, rows.start + frames))
        fill = batch - len(group)  # pad the batch so one compiled shape serves every call
        x = np.concatenate([np.stack(xs), np.zeros((fill, window, xs[0].shape[-1]), np.float32)]).astype(np.float32)
        scene = None
        if scenes:
            sc = np.stack(scenes)
            scene = np.concatenate([sc, np.zeros((fill,) + sc.shape[1:], np.float32)])
        codes, recon = (np.asarray(a) for a in encode_decode(x, scene))
        for j, (i, start, keep0, keep1, offset) in enumerate(group):
            t_first = start // fpt
            codes_all[offset + keep0:offset + keep1] = codes[j, keep0 - t_first:keep1 - t_first]
            recon_all[(offset + keep0) * fpt:(offset + keep1) * fpt] = \
                recon[j, (keep0 - t_first) * fpt:(keep1 - t_first) * fpt]
        bar.update(len(group))
    bar.close()
    chunked.atomic_save_npy(os.path.join(out, "codes.npy"), codes_all)
    chunked.atomic_save_npy(os.path.join(out, "recon.npy"), recon_all)
    chunked.atomic_write_json(os.path.join(out, cache.META), {
        "checkpoint": {"step": step, "digest": digest}, "motion_key": cache.part_key(config, "motion"),
        "codebook_size": int(config.model.codebook_size), "frames_per_token": fpt, "sequences": records})
