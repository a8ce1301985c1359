"""A plain eager PyTorch copy of the tokenizer (scemos_jax.models.tokenizer.MotionVQVAE), for benchmarks.

Same layers, widths, kernels, dilations, paddings, resampling, norms, activations, codebook (nearest
code by a distance matmul, EMA update with Laplace smoothing and dead-code reset) and loss
(grouped smooth-L1 + velocity + β·commit) as ours, with the same parameter count
(`compare_train.py` checks it). Torch's layout is channels-first (B, C, T), its native conv layout.
Only the concat fusion of a raw flattened height map (the `paper` config) is built; that is what
the benchmark compares. Nothing here is imported by scemos_jax.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from scemos_jax.motion.layout import GROUPS

ACTS = {"relu": F.relu, "silu": F.silu, "gelu": lambda x: F.gelu(x, approximate="tanh")}


class FrameNorm(nn.Module):
    """Per-frame norm over channels of (B, C, T): layer norm, group norm (32 groups) or none."""

    def __init__(self, kind: str, channels: int):
        super().__init__()
        self.kind = kind
        if kind == "layer":
            self.norm = nn.LayerNorm(channels, eps=1e-5)
        elif kind == "group":
            self.groups = min(32, channels)
            self.weight = nn.Parameter(torch.ones(channels))
            self.bias = nn.Parameter(torch.zeros(channels))
        elif kind != "none":
            raise ValueError(f"unknown norm {kind!r}")

    def forward(self, x):
        if self.kind == "none":
            return x
        if self.kind == "layer":
            return self.norm(x.transpose(1, 2)).transpose(1, 2)
        b, c, t = x.shape
        xg = x.reshape(b, self.groups, c // self.groups, t)
        xg = (xg - xg.mean(2, keepdim=True)) * torch.rsqrt(xg.var(2, unbiased=False, keepdim=True) + 1e-5)
        return xg.reshape(b, c, t) * self.weight[:, None] + self.bias[:, None]


class Conv1d(nn.Conv1d):
    """Conv1d with explicit (left, right) padding: causal = (span, 0), else split around the centre."""

    def __init__(self, cin, cout, k, stride=1, dilation=1, causal=False, padding=None):
        super().__init__(cin, cout, k, stride=stride, dilation=dilation)
        span = dilation * (k - 1)
        self.pad = padding if padding is not None else (span, 0) if causal else (span // 2, span - span // 2)

    def forward(self, x):
        return super().forward(F.pad(x, self.pad))


class ResBlock(nn.Module):
    def __init__(self, width, dilation, causal, norm, act):
        super().__init__()
        self.act = ACTS[act]
        self.norm1, self.norm2 = FrameNorm(norm, width), FrameNorm(norm, width)
        self.conv1 = Conv1d(width, width, 3, dilation=dilation, causal=causal)
        self.conv2 = Conv1d(width, width, 1)

    def forward(self, x):
        h = self.conv1(self.act(self.norm1(x)))
        return x + self.conv2(self.act(self.norm2(h)))


def res_stack(width, depth, growth, causal, norm, act, reverse=False):
    dilations = [growth**i for i in range(depth)]
    return nn.Sequential(*[ResBlock(width, d, causal, norm, act) for d in (dilations[::-1] if reverse else dilations)])


class Upsample(nn.Module):
    """Nearest ×2 repeat, then a kernel-3 conv."""

    def __init__(self, width, causal):
        super().__init__()
        self.conv = Conv1d(width, width, 3, causal=causal)

    def forward(self, x):
        return self.conv(torch.repeat_interleave(x, 2, dim=2))


class Encoder(nn.Module):
    def __init__(self, cin, width, code_dim, down_t, depth, growth, norm, act, causal):
        super().__init__()
        self.act = ACTS[act]
        self.conv_in = Conv1d(cin, width, 3, causal=causal)
        stages = []
        for _ in range(down_t):
            stages += [Conv1d(width, width, 4, stride=2, padding=(2, 0) if causal else (1, 1)),
                       res_stack(width, depth, growth, causal, norm, act)]
        self.stages = nn.Sequential(*stages)
        self.conv_out = Conv1d(width, code_dim, 3, causal=causal)

    def forward(self, x):
        return self.conv_out(self.stages(self.act(self.conv_in(x))))


class Decoder(nn.Module):
    def __init__(self, code_dim, scene_dim, width, cout, down_t, depth, growth, norm, act, causal):
        super().__init__()
        self.act = ACTS[act]
        self.conv_in = Conv1d(code_dim, width, 3, causal=causal)
        self.fuse = nn.Linear(width + scene_dim, width) if scene_dim else None
        stages = []
        for _ in range(down_t):
            stages += [res_stack(width, depth, growth, causal, norm, act, reverse=True), Upsample(width, causal)]
        self.stages = nn.Sequential(*stages)
        self.conv_mid = Conv1d(width, width, 3, causal=causal)
        self.conv_out = Conv1d(width, cout, 3, causal=causal)

    def forward(self, z, scene):
        h = self.act(self.conv_in(z))
        if self.fuse is not None:
            h = self.fuse(torch.cat([h, scene], dim=1).transpose(1, 2)).transpose(1, 2)
        h = self.act(self.conv_mid(self.stages(h)))
        return self.conv_out(h)


class Quantizer(nn.Module):
    """EMA codebook in buffers (not parameters), updated in place when training."""

    def __init__(self, k, d, decay=0.99, eps=1e-5, dead_fraction=0.02):
        super().__init__()
        self.k, self.decay, self.eps, self.dead = k, decay, eps, dead_fraction
        codes = torch.randn(k, d)
        self.register_buffer("codebook", codes)
        self.register_buffer("embed_sum", torch.zeros(k, d))
        self.register_buffer("cluster_size", torch.zeros(k))

    def forward(self, z):
        b, d, n = z.shape
        flat = z.transpose(1, 2).reshape(b * n, d)
        with torch.no_grad():
            x = flat.detach()
            d2 = (x * x).sum(1, keepdim=True) - 2.0 * x @ self.codebook.T + (self.codebook**2).sum(1)[None]
            assign = d2.argmin(1)
            z_q = self.codebook[assign]
        commit = (flat - z_q).pow(2).mean()
        if self.training:
            with torch.no_grad():
                onehot = F.one_hot(assign, self.k).float()
                self.cluster_size.mul_(self.decay).add_(onehot.sum(0), alpha=1 - self.decay)
                self.embed_sum.mul_(self.decay).add_(onehot.T @ x, alpha=1 - self.decay)
                total = self.cluster_size.sum()
                smoothed = (self.cluster_size + self.eps) / (total + self.k * self.eps) * total
                codebook = self.embed_sum / smoothed[:, None]
                share = total / self.k
                dead = self.cluster_size < self.dead * share
                fresh = x[torch.randint(0, b * n, (self.k,))]
                self.codebook.copy_(torch.where(dead[:, None], fresh, codebook))
                self.embed_sum.copy_(torch.where(dead[:, None], fresh * share, self.embed_sum))
                self.cluster_size.copy_(torch.where(dead, share, self.cluster_size))
        z_st = flat + (z_q - flat).detach()
        return z_st.reshape(b, n, d).transpose(1, 2), commit


class TorchVQVAE(nn.Module):
    """(B, T, 263) motion + (B, T/4, g, g) height maps -> reconstruction (B, T, 263), commit loss."""

    def __init__(self, input_dim=263, width=512, code_dim=512, codebook_size=1024, down_t=2, depth=3,
                 dilation_growth=3, norm="none", act="relu", causal=True, encoder_causal=False,
                 scene_grid=32, ema_decay=0.99, dead_fraction=0.02):
        super().__init__()
        self.encoder = Encoder(input_dim, width, code_dim, down_t, depth, dilation_growth, norm, act, encoder_causal)
        self.quantizer = Quantizer(codebook_size, code_dim, ema_decay, dead_fraction=dead_fraction)
        self.decoder = Decoder(code_dim, scene_grid * scene_grid, width, input_dim, down_t, depth,
                               dilation_growth, norm, act, causal)

    def forward(self, motion, heightmap):
        z_q, commit = self.quantizer(self.encoder(motion.transpose(1, 2)))
        scene = heightmap.flatten(2).transpose(1, 2)
        return self.decoder(z_q, scene).transpose(1, 2), commit


def smooth_l1(x):
    ax = x.abs()
    return torch.where(ax < 1.0, 0.5 * x * x, ax - 0.5)


def tokenizer_loss(recon, motion, commit, lambda_rec=1.0, lambda_vel=0.5, beta=0.1):
    """Ours with every frame valid: mean over groups of the group's smooth-L1 mean, velocity, commit."""
    err = smooth_l1(recon - motion)
    rec = sum(err[..., sl].mean() for sl in GROUPS.values()) / len(GROUPS)
    vel = smooth_l1((recon[:, 1:] - recon[:, :-1]) - (motion[:, 1:] - motion[:, :-1])).mean()
    return lambda_rec * rec + lambda_vel * vel + beta * commit


def from_config(config) -> TorchVQVAE:
    """The reference for an experiments/tokenizer.py config (heightmap + concat with a raw map only)."""
    m = config.model
    if config.scene.repr != "heightmap" or config.scene.fusion != "concat" or int(m.scene.proj_dim):
        raise ValueError("the torch reference builds only scene.repr=heightmap, fusion=concat, proj_dim=0")
    return TorchVQVAE(int(m.input_dim), int(m.width), int(m.code_dim), int(m.codebook_size), int(m.down_t),
                      int(m.depth), int(m.dilation_growth), str(m.norm), str(m.act), bool(m.causal),
                      bool(m.encoder_causal), int(config.scene.grid), float(m.ema_decay), float(m.dead_fraction))


def make_step(model: TorchVQVAE, lr: float, loss_weights: dict):
    """One Adam training step on a batch {"motion", "heightmap"} -> loss (a Python float)."""
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    model.train()

    def step(batch):
        opt.zero_grad(set_to_none=True)
        recon, commit = model(batch["motion"], batch["heightmap"])
        loss = tokenizer_loss(recon, batch["motion"], commit, **loss_weights)
        loss.backward()
        opt.step()
        return loss.item()

    return step
