"""The DINOv2 image encoder end to end (resize, crop, normalise, DINOv2, 7×7 pooling) against torch."""

import os

os.environ.setdefault("TRANSFORMERS_VERBOSITY", "error")

import numpy as np
import pytest
import torch
from transformers import Dinov2WithRegistersConfig, Dinov2WithRegistersModel

from scemos_jax.encoders import dinov2
from scemos_jax.encoders.image import IMAGENET_MEAN, IMAGENET_STD, load_image_encoder, random_image_encoder
from scemos_jax.errors import DataError, ScemosError


@pytest.fixture(scope="session")
def checkpoint(tmp_path_factory):
    torch.manual_seed(6)
    cfg = Dinov2WithRegistersConfig(hidden_size=32, num_hidden_layers=1, num_attention_heads=4, image_size=518 // 7, patch_size=14, num_register_tokens=2)
    model = Dinov2WithRegistersModel(cfg).eval()
    with torch.no_grad():
        model.embeddings.position_embeddings.normal_()
    folder = tmp_path_factory.mktemp("dinov2-image")
    model.save_pretrained(folder, safe_serialization=True)
    return model, folder


@pytest.fixture(scope="session")
def encoder(checkpoint):
    return load_image_encoder(checkpoint[1], batch_size=2)


def _torch_reference(model, images):
    x = torch.from_numpy(images.astype(np.float32)).permute(0, 3, 1, 2)
    h, w = x.shape[2:]
    size = (224, int(w * 224 / h)) if h <= w else (int(h * 224 / w), 224)
    x = torch.nn.functional.interpolate(x, size=size, mode="bicubic", align_corners=False, antialias=True).clamp(0, 255)
    top, left = (size[0] - 224) // 2, (size[1] - 224) // 2
    x = x[:, :, top : top + 224, left : left + 224] / 255.0
    x = (x - torch.tensor(IMAGENET_MEAN)[:, None, None]) / torch.tensor(IMAGENET_STD)[:, None, None]
    with torch.no_grad():
        tokens = model(pixel_values=x).last_hidden_state[:, 3:]  # drop CLS and 2 registers
    grid = tokens.reshape(len(images), 16, 16, -1).permute(0, 3, 1, 2)
    return torch.nn.functional.adaptive_avg_pool2d(grid, 7).flatten(2).transpose(1, 2).numpy()


def test_matches_torch_pipeline(checkpoint, encoder):
    images = np.random.default_rng(7).integers(0, 256, (3, 240, 300, 3), dtype=np.uint8)
    out = encoder.encode(images)
    ref = _torch_reference(checkpoint[0], images)
    assert out.shape == (3, 49, 32) and out.dtype == np.float32
    assert np.abs(out - ref).max() / np.abs(ref).max() < 1e-4
    assert encoder.pretrained and len(encoder.weights_hash) == 64


def test_square_224_is_not_resized(checkpoint, encoder):
    images = np.random.default_rng(8).integers(0, 256, (2, 224, 224, 3), dtype=np.uint8)
    ref = _torch_reference(checkpoint[0], images)
    assert np.abs(encoder.encode(images) - ref).max() / np.abs(ref).max() < 1e-4


def test_bad_images_raise(encoder):
    with pytest.raises(ScemosError, match=r"\(B, H, W, 3\)"):
        encoder.encode(np.zeros((2, 224, 224), np.uint8))
    with pytest.raises(ScemosError, match="uint8"):
        encoder.encode(np.zeros((1, 224, 224, 3), np.float32))
    with pytest.raises(ScemosError, match="empty"):
        encoder.encode(np.zeros((1, 0, 224, 3), np.uint8))


def test_random_encoder_is_marked_untrained():
    settings = dinov2.Dinov2Settings(hidden_size=16, num_layers=1, num_heads=2, patch_size=14, image_size=28)
    enc = random_image_encoder(settings, seed=0, batch_size=1)
    out = enc.encode(np.full((1, 224, 224, 3), 128, np.uint8))
    assert out.shape == (1, 49, 16) and np.isfinite(out).all()
    assert not enc.pretrained and len(enc.weights_hash) == 64


def test_missing_checkpoint(tmp_path):
    with pytest.raises(DataError, match="does not exist"):
        load_image_encoder(tmp_path / "dinov2-base")
