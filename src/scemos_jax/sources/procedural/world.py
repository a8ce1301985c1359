"""`synthesize`: the whole procedural dataset (rooms + motions), computed in a process pool and
written in scene order, so the same seed gives a byte-identical dataset whatever the worker count."""

from __future__ import annotations

import multiprocessing
import os
import sys

import numpy as np
from tqdm import tqdm

from scemos_jax.dataset.writer import DatasetWriter
from scemos_jax.errors import ScemosError
from scemos_jax.sources.procedural.character import FPS
from scemos_jax.sources.procedural.room import GENERATOR, make_room
from scemos_jax.sources.procedural.sequences import Rejected, make_sequence

MOTIONS_VERSION = 2       # 2: the gait of docs/synthetic_motions.md (steady pelvis, heel-off, blended turns)
MAX_ATTEMPTS = 8          # tries per sequence before the slot is left empty


def split_scenes(num_scenes: int, seed: int, extra_train_scenes: int = 0) -> list[str]:
    """Split of each scene index, 70/10/20 train/val/test by a seeded permutation; with N >= 3
    every split gets at least one scene. `extra_train_scenes` more rooms follow, all train: the
    first N keep the split they have without them (the permutation is of N only)."""
    n_val = max(1, round(0.1 * num_scenes)) if num_scenes >= 3 else 0
    n_test = max(1, round(0.2 * num_scenes)) if num_scenes >= 3 else 0
    order = np.random.default_rng(np.random.SeedSequence([seed, 0x5EED])).permutation(num_scenes)
    out = ["train"] * num_scenes
    for k, i in enumerate(order):
        out[int(i)] = "val" if k < n_val else ("test" if k < n_val + n_test else "train")
    return out + ["train"] * int(extra_train_scenes)


def make_scene(task: tuple) -> dict:
    """Worker: one room and its sequences from its own SeedSequence (plain arrays and dataclasses)."""
    index, seq_seed, sequences_per_scene, max_seconds = task
    scene_id = f"scene_{index:04d}"
    room_ss, motion_ss = seq_seed.spawn(2)
    room = make_room(np.random.default_rng(room_ss), scene_id)
    out, rejected, dropped = [], 0, []
    for k, ss in enumerate(motion_ss.spawn(sequences_per_scene)):
        rng = np.random.default_rng(ss)
        seq_id = f"{scene_id}_seq{k:02d}"
        for _ in range(MAX_ATTEMPTS):
            try:
                seq = make_sequence(room, rng, fps=FPS, max_seconds=max_seconds)
            except Rejected as e:
                rejected += 1
                reason = str(e)
                continue
            out.append({"id": seq_id, "joints": seq.joints, "annotations": seq.annotations, "height": seq.height})
            break
        else:
            dropped.append(f"{seq_id} not written: {MAX_ATTEMPTS} drawn sequences broke the checks, the last: {reason}")
    return {"scene_id": scene_id, "mesh": room.mesh, "objects": room.objects, "info": room.info,
            "sequences": out, "rejected": rejected, "dropped": dropped}


def scene_tasks(seed: int, splits: list[str], per_scene: int, train_per_scene: int | None,
                max_seconds: float) -> list[tuple]:
    """make_scene's task of every room. A train room draws `train_per_scene` sequences (more navigation
    supervision); SeedSequence.spawn is prefix-stable, so its first `per_scene` are the same as without."""
    if train_per_scene is not None and train_per_scene < 1:
        raise ScemosError(f"--train-sequences-per-scene must be >= 1, got {train_per_scene}")
    counts = [int(train_per_scene) if train_per_scene is not None and split == "train" else per_scene
              for split in splits]
    return [(i, ss, counts[i], max_seconds)
            for i, ss in enumerate(np.random.SeedSequence(seed).spawn(len(splits)))]


def synthesize(out_dir: str, num_scenes: int = 100, seed: int = 0, sequences_per_scene: int = 4,
               workers: int = 2, progress: bool = True, max_seconds: float = 40.0,
               overwrite: bool = False, train_sequences_per_scene: int | None = None,
               extra_train_scenes: int = 0) -> str:
    """Write the procedural dataset to `out_dir` (docs/dataset_format.md) and return its path.

    Scene i is made from np.random.SeedSequence(seed).spawn(number of rooms)[i]; workers only change
    the speed, never the bytes. `train_sequences_per_scene` (default: sequences_per_scene) gives
    train rooms more sequences; val and test rooms keep theirs (see scene_tasks).
    `extra_train_scenes` adds rooms num_scenes, num_scenes + 1, ... to the train split: the spawn is
    prefix-stable and the split permutes the first num_scenes only, so every room, sequence and split
    of the world without them is unchanged (more rooms to learn from, the same val and test cases).
    """
    if num_scenes < 1:
        raise ScemosError(f"--scenes must be >= 1, got {num_scenes}")
    if sequences_per_scene < 1:
        raise ScemosError(f"--sequences-per-scene must be >= 1, got {sequences_per_scene}")
    if extra_train_scenes < 0:
        raise ScemosError(f"--extra-train-scenes must be >= 0, got {extra_train_scenes}")
    splits = split_scenes(num_scenes, seed, extra_train_scenes)
    tasks = scene_tasks(seed, splits, sequences_per_scene, train_sequences_per_scene, max_seconds)
    info = {"generator": GENERATOR, "motions_version": MOTIONS_VERSION, "seed": seed,
            "num_scenes": num_scenes, "sequences_per_scene": sequences_per_scene, "fps": FPS,
            "max_seconds": max_seconds}
    if train_sequences_per_scene is not None:
        info["train_sequences_per_scene"] = int(train_sequences_per_scene)
    if extra_train_scenes:
        info["extra_train_scenes"] = int(extra_train_scenes)
    rejected = 0
    with DatasetWriter(out_dir, name=f"synthetic-seed{seed}", source="synthetic", info=info,
                       overwrite=overwrite) as w:
        pool = None
        if workers > 1:
            # spawn: safe under `if __name__ == "__main__"` and with JAX threads in the parent.
            pool = multiprocessing.get_context("spawn").Pool(min(workers, len(tasks)))
            results = pool.imap(make_scene, tasks, chunksize=1)
        else:
            results = map(make_scene, tasks)
        try:
            for i, r in enumerate(tqdm(results, total=len(tasks), desc="synth scenes", disable=not progress)):
                w.add_scene(r["scene_id"], r["mesh"], r["objects"], splits[i], room=r["info"])
                for s in r["sequences"]:
                    w.add_sequence(s["id"], r["scene_id"], s["joints"], FPS, s["annotations"])
                rejected += r["rejected"]
                for line in r["dropped"]:
                    tqdm.write(line, file=sys.stderr)      # the refused sequence, by name and reason
        finally:
            if pool is not None:
                pool.terminate()
                pool.join()
    return os.path.abspath(out_dir)
