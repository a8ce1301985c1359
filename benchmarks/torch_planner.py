"""A plain eager PyTorch copy of the planner (scemos_jax.models.planner.MotionPlanner with the BEV
CNN of scemos_jax.models.bev_cnn), for benchmarks.

Same prefix [text (Lt) | 49 BEV patches | motion tokens], the same attention mask, per-token
condition projection, learned null embeddings for classifier-free guidance, pre-LN blocks (tanh
GELU, dropout on the attention and MLP outputs), final norm and a K+1-way head; the BEV CNN has the
same five stride-2 stages with TF-style "SAME" padding, group norm and SiLU. Parameter counts
equal ours (`compare_train.py` checks it). Attention uses torch's scaled_dot_product_attention, the
call a plain PyTorch implementation would use. Nothing here is imported by scemos_jax.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def _groups(c: int) -> int:
    return 8 if c % 8 == 0 else 1


class SameConv(nn.Conv2d):
    """3×3 conv with TF "SAME" padding (a stride-2 conv of an even input pads 0 before, 1 after)."""

    def forward(self, x):
        s, k, h = self.stride[0], self.kernel_size[0], x.shape[-1]
        total = max((-(-h // s) - 1) * s + k - h, 0)
        return super().forward(F.pad(x, (total // 2, total - total // 2) * 2))


class BevCNN(nn.Module):
    """(B, H, W, 3) image (uint8 is scaled to [0, 1]) -> (B, 49, out_dim) (224 -> 7 in five stride-2 stages)."""

    def __init__(self, widths=(32, 64, 128, 256, 256), out_dim=256):
        super().__init__()
        layers, cin = [], 3
        for w in widths:
            layers.append(nn.ModuleDict({
                "down": SameConv(cin, w, 3, stride=2), "norm1": nn.GroupNorm(_groups(w), w, eps=1e-6),
                "res": SameConv(w, w, 3), "norm2": nn.GroupNorm(_groups(w), w, eps=1e-6)}))
            cin = w
        self.stages = nn.ModuleList(layers)
        self.out = nn.Linear(cin, out_dim)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN)[None, :, None, None])
        self.register_buffer("std", torch.tensor(IMAGENET_STD)[None, :, None, None])

    def forward(self, image):
        x = image.permute(0, 3, 1, 2).float()
        if not image.is_floating_point():
            x = x / 255.0
        x = (x - self.mean) / self.std
        for st in self.stages:
            x = F.silu(st["norm1"](st["down"](x)))
            x = x + F.silu(st["norm2"](st["res"](x)))
        return self.out(x.flatten(2).transpose(1, 2))


class Block(nn.Module):
    def __init__(self, width, heads, mlp_ratio, dropout):
        super().__init__()
        self.heads = heads
        self.ln1, self.ln2 = nn.LayerNorm(width, eps=1e-6), nn.LayerNorm(width, eps=1e-6)
        self.q, self.k, self.v, self.o = (nn.Linear(width, width) for _ in range(4))
        self.fc1, self.fc2 = nn.Linear(width, mlp_ratio * width), nn.Linear(mlp_ratio * width, width)
        self.drop = nn.Dropout(dropout)

    def forward(self, x, mask):
        b, s, c = x.shape
        h = self.ln1(x)
        split = lambda t: t.view(b, s, self.heads, c // self.heads).transpose(1, 2)
        a = F.scaled_dot_product_attention(split(self.q(h)), split(self.k(h)), split(self.v(h)), attn_mask=mask)
        x = x + self.drop(self.o(a.transpose(1, 2).reshape(b, s, c)))
        return x + self.drop(self.fc2(F.gelu(self.fc1(self.ln2(x)), approximate="tanh")))


class TorchPlanner(nn.Module):
    def __init__(self, codebook_size=1024, width=512, num_layers=8, num_heads=8, mlp_ratio=4, dropout=0.1,
                 max_len=128, num_bev_tokens=49, text_dim=384, bev_cnn_widths=(32, 64, 128, 256, 256),
                 bev_cnn_dim=256):
        super().__init__()
        p = lambda *shape: nn.Parameter(torch.randn(*shape) * 0.02)
        self.bev_cnn = BevCNN(tuple(bev_cnn_widths), bev_cnn_dim)
        self.text_proj, self.bev_proj = nn.Linear(text_dim, width), nn.Linear(bev_cnn_dim, width)
        self.null_text, self.null_bev = p(width), p(num_bev_tokens, width)
        self.segment_embed, self.bev_pos = p(2, width), p(num_bev_tokens, width)
        self.token_embed = nn.Embedding(codebook_size + 3, width)
        self.pos_embed = p(max_len, width)
        self.cond_proj = nn.Linear(2 * width, width)
        self.blocks = nn.ModuleList(Block(width, num_heads, mlp_ratio, dropout) for _ in range(num_layers))
        self.final_norm = nn.LayerNorm(width, eps=1e-6)
        self.head = nn.Linear(width, codebook_size + 1)

    def forward(self, tokens, text, text_mask, bev_image, drop_text, drop_bev):
        b, lt = text_mask.shape
        t = self.text_proj(text)
        null_t = torch.zeros_like(t)
        null_t[:, 0] = self.null_text
        t = torch.where(drop_text[:, None, None], null_t, t)
        first = (torch.arange(lt) == 0)[None]
        t_valid = torch.where(drop_text[:, None], first, text_mask)
        v = self.bev_proj(self.bev_cnn(bev_image))
        v = torch.where(drop_bev[:, None, None], self.null_bev[None], v)
        w = t_valid.float()[..., None]
        t_pool = (t * w).sum(1) / w.sum(1).clamp(min=1.0)
        cond = self.cond_proj(torch.cat([t_pool, v.mean(1)], -1))
        prefix = torch.cat([t + self.segment_embed[0], v + self.bev_pos + self.segment_embed[1]], 1)
        valid = torch.cat([t_valid, torch.ones(v.shape[:2], dtype=torch.bool)], 1)
        n, p = tokens.shape[1], prefix.shape[1]
        x = torch.cat([prefix, self.token_embed(tokens) + self.pos_embed[:n] + cond[:, None]], 1)
        qi, kj = torch.arange(p + n)[:, None], torch.arange(p + n)[None]
        structure = torch.where(kj < p, True, (qi >= p) & (kj <= qi))
        key_ok = torch.cat([valid, torch.ones(b, n, dtype=torch.bool)], 1)[:, None, :]
        mask = (structure[None] & key_ok)[:, None]
        for blk in self.blocks:
            x = blk(x, mask)
        return self.head(self.final_norm(x[:, p:]))


def from_config(config) -> TorchPlanner:
    m = config.model
    if config.encoders.bev != "cnn":
        raise ValueError("the torch reference builds only the BEV CNN planner (encoders.bev=cnn)")
    return TorchPlanner(int(m.codebook_size), int(m.width), int(m.num_layers), int(m.num_heads), int(m.mlp_ratio),
                        float(m.dropout), int(m.max_len), int(m.num_bev_tokens), int(config.encoders.text_dim),
                        tuple(m.bev_cnn_widths), int(m.bev_cnn_dim))


def make_step(model: TorchPlanner, lr: float, b1: float, b2: float, weight_decay: float, clip_norm: float,
              p_drop_text: float, p_drop_bev: float):
    """One AdamW step (global-norm clipping as ours) on a planner batch -> loss (a Python float)."""
    opt = torch.optim.AdamW(model.parameters(), lr=lr, betas=(b1, b2), weight_decay=weight_decay)
    model.train()

    def step(batch):
        opt.zero_grad(set_to_none=True)
        b = batch["tokens"].shape[0]
        drop_text, drop_bev = torch.rand(b) < p_drop_text, torch.rand(b) < p_drop_bev
        logits = model(batch["tokens"].long(), batch["text"], batch["text_mask"], batch["bev_image"], drop_text, drop_bev)
        mask = batch["loss_mask"]
        targets = torch.where(mask > 0, batch["targets"], torch.zeros_like(batch["targets"])).long()
        ce = F.cross_entropy(logits.flatten(0, 1), targets.flatten(), reduction="none").view_as(mask)
        loss = (ce * mask).sum() / mask.sum().clamp(min=1.0)
        loss.backward()
        if clip_norm > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), clip_norm)
        opt.step()
        return loss.item()

    return step
