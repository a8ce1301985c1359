"""The tokenizer's outputs stored in its workdir: code indices and decoded reconstructions per sequence.

Layout: `W/tokens/<checkpoint id>/` with `codes.npy` (total tokens,) int32, `recon.npy`
(total frames, 263) float32 (normalised reconstructions, 4 frames per token) and `meta.json`
(checkpoint step and digest, motion-cache key, codebook size, and per sequence: id, split,
token_offset, num_tokens, frame_offset = 4·token_offset). The checkpoint id is
`step<step>-<first 12 hex of the checkpoint's state digest>`, so two tokenizers never collide.
"""

from __future__ import annotations

import os

import numpy as np

from scemos_jax.data.cache import load_array, read_meta
from scemos_jax.errors import ScemosError

TOKENS_DIR = "tokens"


def checkpoint_id(step: int, digest: str) -> str:
    return f"step{int(step)}-{digest[:12]}"


def tokens_dir(workdir: str, step: int | None = None, digest: str | None = None, which: str = "latest") -> str:
    """W/tokens/<checkpoint id> of the given checkpoint (default: the newest, or with `which="best"`
    the best by validation loss)."""
    from scemos_jax.train.checkpoint import checkpoint_identity

    if step is None or digest is None:
        step, digest = checkpoint_identity(workdir, which)
    return os.path.join(os.path.abspath(workdir), TOKENS_DIR, checkpoint_id(step, digest))


class TokenStore:
    """Read side: `codes` and `recon` memory-mapped, `sequences` by id."""

    def __init__(self, directory: str):
        self.directory = directory
        self.meta = read_meta(directory)
        self.by_id = {s["id"]: s for s in self.meta["sequences"]}
        self.codes = load_array(directory, "codes.npy")
        self.recon = load_array(directory, "recon.npy")
        self.codebook_size = int(self.meta["codebook_size"])

    def sequence_codes(self, seq_id: str) -> np.ndarray:
        s = self.by_id[seq_id]
        return np.asarray(self.codes[s["token_offset"]:s["token_offset"] + s["num_tokens"]])

    def frame_rows(self, seq_id: str) -> int:
        return int(self.by_id[seq_id]["frame_offset"])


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
