"""An adaLN-Zero diffusion transformer over the action chunk (`--backbone transformer`).

DiT (Peebles & Xie 2023) adapted to 1-D action sequences, as Imit-Diff and others use a diffusion
transformer in place of Diffusion Policy's U-Net. It has the U-Net's interface, so the encoders,
objectives, samplers and the plugin's condition vector stay as they are:

    noise_pred_net(x_t (B, horizon, action_dim), t (B,), global_cond (B, cond_dim)) -> (B, horizon, action_dim)

Every horizon step is a token; tokens attend to each other (no causal mask: the whole chunk is
denoised together, as the U-Net's convolutions see both sides). The timestep and the observation
condition enter through adaptive LayerNorm, not as tokens: c = time_mlp(sinusoid(t)) + cond_emb(obs)
sets a shift, scale and gate per block (adaLN-Zero: the gates start at zero, so each block starts as
the identity). docs/training.md, "Transformer backbone", lists every operation for dp_native.
"""
import math

import torch
import torch.nn.functional as F
from torch import nn

from .unet import SinusoidalPosEmb

LN_EPS = 1e-6


def modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """x (B, T, E) with per-row shift and scale (B, E): x (1 + scale) + shift."""
    return x * (1 + scale[:, None, :]) + shift[:, None, :]


class DiTBlock(nn.Module):
    """x += g1 attn(modulate(LN(x))); x += g2 mlp(modulate(LN(x))); LN without affine terms."""

    def __init__(self, n_emb: int, n_head: int, mlp_ratio: int, p_drop_attn: float):
        super().__init__()
        self.n_head = n_head
        self.p_drop_attn = p_drop_attn
        self.qkv = nn.Linear(n_emb, 3 * n_emb)
        self.proj = nn.Linear(n_emb, n_emb)
        self.fc1 = nn.Linear(n_emb, mlp_ratio * n_emb)
        self.fc2 = nn.Linear(mlp_ratio * n_emb, n_emb)
        self.ada = nn.Linear(n_emb, 6 * n_emb)  # applied to SiLU(c)

    def attention(self, x: torch.Tensor) -> torch.Tensor:
        b, t, e = x.shape
        h, d = self.n_head, e // self.n_head
        q, k, v = self.qkv(x).reshape(b, t, 3, h, d).permute(2, 0, 3, 1, 4)  # each (B, h, T, d)
        att = (q @ k.transpose(-1, -2)) / math.sqrt(d)
        att = F.dropout(att.softmax(dim=-1), self.p_drop_attn, self.training)
        return self.proj((att @ v).transpose(1, 2).reshape(b, t, e))

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        shift1, scale1, gate1, shift2, scale2, gate2 = self.ada(F.silu(c)).chunk(6, dim=1)
        e = x.shape[-1]
        x = x + gate1[:, None, :] * self.attention(modulate(F.layer_norm(x, (e,), eps=LN_EPS), shift1, scale1))
        h = modulate(F.layer_norm(x, (e,), eps=LN_EPS), shift2, scale2)
        return x + gate2[:, None, :] * self.fc2(F.gelu(self.fc1(h)))


class DiT1D(nn.Module):
    def __init__(self, input_dim: int, global_cond_dim: int, horizon: int, n_emb: int = 128, n_layer: int = 4,
                 n_head: int = 4, mlp_ratio: int = 4, p_drop_attn: float = 0.1):
        super().__init__()
        if n_emb % n_head or n_emb % 2:
            raise ValueError(f"transformer: n_emb {n_emb} must be even and divisible by n_head {n_head}")
        self.horizon = horizon
        self.input_emb = nn.Linear(input_dim, n_emb)
        self.pos_emb = nn.Parameter(torch.randn(1, horizon, n_emb) * 0.02)
        self.time_emb = SinusoidalPosEmb(n_emb)
        self.time_mlp = nn.Sequential(nn.Linear(n_emb, n_emb), nn.SiLU(), nn.Linear(n_emb, n_emb))
        self.cond_emb = nn.Linear(global_cond_dim, n_emb)
        self.blocks = nn.ModuleList([DiTBlock(n_emb, n_head, mlp_ratio, p_drop_attn) for _ in range(n_layer)])
        self.final_ada = nn.Linear(n_emb, 2 * n_emb)
        self.head = nn.Linear(n_emb, input_dim)
        # adaLN-Zero: every block's modulation and the output start at zero.
        for layer in [b.ada for b in self.blocks] + [self.final_ada, self.head]:
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    def forward(self, sample: torch.Tensor, timestep, global_cond: torch.Tensor) -> torch.Tensor:
        b, t, _ = sample.shape
        if t != self.horizon:
            raise ValueError(f"transformer: expected a chunk of {self.horizon} steps, got {t}")
        if not torch.is_tensor(timestep):
            timestep = torch.tensor([timestep], dtype=torch.float32, device=sample.device)
        elif timestep.dim() == 0:
            timestep = timestep[None].to(sample.device)
        timestep = timestep.expand(b)
        c = self.time_mlp(self.time_emb(timestep)) + self.cond_emb(global_cond)
        x = self.input_emb(sample) + self.pos_emb
        for block in self.blocks:
            x = block(x, c)
        shift, scale = self.final_ada(F.silu(c)).chunk(2, dim=1)
        return self.head(modulate(F.layer_norm(x, (x.shape[-1],), eps=LN_EPS), shift, scale))
