"""`scemos bench encoders`: texts/s of the MiniLM text encoder and images/s of DINOv2 image encoders.

Measures the jitted encode path (tokenisation or pre-processing included) after one warm-up call;
the best of `--repeats` timed calls is reported. The DINOv2 models are random (throughput does not
depend on the weights): a small one and a ViT-B/14-sized one (dinov2-base's shape) at 224 px.
"""

from __future__ import annotations

import time

import jax
import numpy as np

HELP = "text encoder texts/s (MiniLM) and DINOv2 image encoder images/s"

TEXT_BATCH, TEXT_LENGTH = 32, 32
IMAGE_BATCH = 8
SENTENCES = [
    "walk to the sofa and sit down",
    "turn around and lie on the bed",
    "step up onto the platform, then walk to the window",
    "pick up the cup from the table",
]


def _best_time(fn, repeats: int) -> float:
    fn()  # warm-up: compilation
    best = float("inf")
    for _ in range(max(1, repeats)):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def _record(encoder, kind: str, batch: int, seconds: float, **extra) -> dict:
    return {
        "bench": "encoders",
        "encoder": encoder.name,
        "kind": kind,
        "pretrained": encoder.pretrained,
        "batch": batch,
        "seconds_per_batch": round(seconds, 5),
        f"{kind}_per_s": round(batch / seconds, 2),
        "backend": jax.default_backend(),
        **extra,
    }


def run(args) -> list[dict]:
    from scemos_jax.encoders.dinov2 import Dinov2Settings
    from scemos_jax.encoders.image import random_image_encoder
    from scemos_jax.encoders.text import load_text_encoder

    repeats = int(getattr(args, "repeats", 5) or 5)
    records = []
    text = load_text_encoder("minilm", batch_size=TEXT_BATCH)
    texts = [SENTENCES[i % len(SENTENCES)] for i in range(TEXT_BATCH)]
    seconds = _best_time(lambda: text.encode(texts, TEXT_LENGTH), repeats)
    records.append(_record(text, "texts", TEXT_BATCH, seconds, max_length=TEXT_LENGTH))

    images = np.random.default_rng(0).integers(0, 256, (IMAGE_BATCH, 224, 224, 3), dtype=np.uint8)
    sizes = {
        "small": Dinov2Settings(hidden_size=64, num_layers=2, num_heads=4, patch_size=14, image_size=224),
        "vit-b14": Dinov2Settings(hidden_size=768, num_layers=12, num_heads=12, patch_size=14, image_size=518),
    }
    for label, settings in sizes.items():
        encoder = random_image_encoder(settings, seed=0, batch_size=IMAGE_BATCH)
        seconds = _best_time(lambda: encoder.encode(images), repeats if label == "small" else min(repeats, 2))
        records.append(_record(encoder, "images", IMAGE_BATCH, seconds, size=label, image_px=224))
    return records
