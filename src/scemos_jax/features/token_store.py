"""The read side of the tokenizer's outputs in its workdir: code indices and decoded reconstructions per sequence.

Layout: `W/tokens/<checkpoint id>/` with `codes.npy` (total tokens,) int32, `recon.npy`
(total frames, 263) float32 (normalised reconstructions, 4 frames per token) and `meta.json`
(checkpoint step and digest, motion-cache key, codebook size, and per sequence: id, split,
token_offset, num_tokens, frame_offset = 4·token_offset). The checkpoint id is
`step<step>-<first 12 hex of the checkpoint's state digest>`, so two tokenizers never collide.
`scemos_jax.train.tokens` writes and finds these folders (it reads the checkpoint's identity).
"""

from __future__ import annotations

import numpy as np

from scemos_jax.features.cache import load_array, read_meta

TOKENS_DIR = "tokens"


def checkpoint_id(step: int, digest: str) -> str:
    return f"step{int(step)}-{digest[:12]}"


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
