"""Flax DINOv2 against transformers (torch CPU): plain, with registers, SwiGLU, other image sizes."""

import os

os.environ.setdefault("TRANSFORMERS_VERBOSITY", "error")

import jax
import numpy as np
import pytest
import torch
from transformers import Dinov2Config, Dinov2Model, Dinov2WithRegistersConfig, Dinov2WithRegistersModel

from scemos_jax.encoders import dinov2
from scemos_jax.errors import ScemosError

VARIANTS = {
    "plain": (Dinov2Model, Dinov2Config, dict(layerscale_value=0.7, mlp_ratio=3)),
    "registers": (Dinov2WithRegistersModel, Dinov2WithRegistersConfig, dict(num_register_tokens=4)),
    "swiglu": (Dinov2Model, Dinov2Config, dict(use_swiglu_ffn=True, qkv_bias=False)),
}


@pytest.fixture(scope="session", params=sorted(VARIANTS))
def checkpoint(request, tmp_path_factory):
    model_cls, config_cls, extra = VARIANTS[request.param]
    torch.manual_seed(3)
    cfg = config_cls(hidden_size=32, num_hidden_layers=2, num_attention_heads=4, image_size=56, patch_size=14, layer_norm_eps=1e-5, **extra)
    model = model_cls(cfg).eval()
    gen = torch.Generator().manual_seed(4)
    with torch.no_grad():
        # random layer scales, tokens and position embeddings, so each is checked
        for name, p in model.named_parameters():
            if any(k in name for k in ("lambda1", "position_embeddings", "register_tokens", "cls_token", "norm")):
                p.copy_(torch.randn(p.shape, generator=gen) * 0.5 + (1.0 if "norm" in name and "weight" in name else 0.0))
    folder = tmp_path_factory.mktemp(f"dinov2-{request.param}")
    model.save_pretrained(folder, safe_serialization=True)
    module, params = dinov2.load(folder)
    return request.param, model, module, params, jax.jit(module.apply)


@pytest.mark.parametrize("size", [56, 42, 70])
def test_matches_transformers(checkpoint, size):
    name, model, module, params, apply = checkpoint
    x = np.random.default_rng(size).normal(size=(2, size, size, 3)).astype(np.float32)
    with torch.no_grad():
        ref = model(pixel_values=torch.from_numpy(x.transpose(0, 3, 1, 2))).last_hidden_state.numpy()
    out = np.asarray(apply({"params": params}, x))
    registers = 4 if name == "registers" else 0
    assert out.shape == (2, 1 + registers + (size // 14) ** 2, 32)
    assert np.abs(out - ref).max() / np.abs(ref).max() < 1e-4


def test_settings_follow_model_type():
    base = dict(hidden_size=32, num_hidden_layers=1, num_attention_heads=4, patch_size=14, image_size=28)
    plain = dinov2.Dinov2Settings.from_config({**base, "model_type": "dinov2", "num_register_tokens": 4})
    regs = dinov2.Dinov2Settings.from_config({**base, "model_type": "dinov2_with_registers", "num_register_tokens": 4})
    assert (plain.num_register_tokens, plain.interpolate_antialias) == (0, False)
    assert (regs.num_register_tokens, regs.interpolate_antialias) == (4, True)
    assert dinov2.Dinov2Settings(32, 1, 4, 14, 28, mlp_ratio=4.0, use_swiglu_ffn=True).mlp_hidden == 88


def test_wrong_image_shape_raises(checkpoint):
    _, _, module, params, _ = checkpoint
    with pytest.raises(ScemosError, match="NHWC"):
        module.apply({"params": params}, np.zeros((1, 3, 56, 56), np.float32))
