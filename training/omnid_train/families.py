"""Model families: what the network's output means and how a noise level enters it.

    ddpm         Diffusion Policy's epsilon network on discrete train timesteps (schedule.py).
    edm          an EDM-preconditioned denoiser (Karras et al. 2022) in the variance-exploding
                 parametrization x = x0 + sigma n:
                     D(x, sigma) = c_skip x + c_out F(c_in x, c_noise(sigma), cond)
                 c_skip = sd^2 / (sigma^2 + sd^2), c_out = sigma sd / sqrt(sigma^2 + sd^2),
                 c_in = 1 / sqrt(sigma^2 + sd^2), c_noise = scale ln(sigma) + offset.
    consistency  a consistency function f(x, sigma) that maps any point of the probability-flow
                 ODE to its end at sigma_min (Song et al. 2023), with the boundary condition
                 built in: c_skip = sd^2 / ((sigma - sigma_min)^2 + sd^2),
                 c_out = (sigma - sigma_min) sd / sqrt(sigma^2 + sd^2); c_in and c_noise as edm.
    flow         rectified flow (Liu et al. 2022): x_t = (1 - t) x0 + t n, t in [0, 1] (t = 1 is
                 noise), the network predicts the velocity v = dx/dt = n - x0 at
                 c_noise = time_scale t.

What the plugin returns through the ABI's `predict_level` (omnid_plugin.h): D(x, sigma) for edm and
consistency (the quantity the two share, so they compose), the velocity for flow. docs/training.md
lists the values used and why.
"""
import math
from dataclasses import asdict, dataclass

import torch

FAMILIES = ("ddpm", "edm", "consistency", "flow")


@dataclass
class FamilyConfig:
    family: str = "ddpm"
    # edm / consistency: Consistency Policy's reference values (actions are normalized to
    # [-1, 1], as there).
    sigma_min: float = 0.02
    sigma_max: float = 80.0
    sigma_data: float = 0.5
    rho: float = 7.0
    # c_noise = noise_scale ln(sigma) + noise_offset. 22 / 50 put sigma = 1 at the U-Net's
    # timestep 50 and sigma 0.1 .. 6.5 at about 0 .. 90, the range Diffusion Policy's
    # squaredcos_cap_v2 timesteps span at those noise levels, so a network warm-started from a
    # DDPM expert sees familiar embedding inputs.
    noise_scale: float = 22.0
    noise_offset: float = 50.0
    # edm training: ln(sigma) ~ N(p_mean, p_std^2) (EDM's values).
    p_mean: float = -1.2
    p_std: float = 1.2
    # flow: c_noise = time_scale t, so t in [0, 1] spans the DDPM timesteps 0 .. 100.
    time_scale: float = 100.0

    def to_dict(self):
        return asdict(self)


def karras_sigmas(n: int, sigma_min: float, sigma_max: float, rho: float) -> torch.Tensor:
    """n noise levels from sigma_max down to sigma_min (Karras et al. eq. 5), float64."""
    if n == 1:
        return torch.tensor([sigma_max], dtype=torch.float64)
    i = torch.arange(n, dtype=torch.float64)
    lo, hi = sigma_min ** (1 / rho), sigma_max ** (1 / rho)
    return (hi + i / (n - 1) * (lo - hi)) ** rho


def edm_scalings(sigma: torch.Tensor, f: FamilyConfig):
    """(c_skip, c_out, c_in, c_noise) for edm, or for consistency with its boundary condition."""
    sd = f.sigma_data
    c_in = 1.0 / torch.sqrt(sigma ** 2 + sd ** 2)
    c_noise = f.noise_scale * torch.log(sigma) + f.noise_offset
    if f.family == "consistency":
        c_skip = sd ** 2 / ((sigma - f.sigma_min) ** 2 + sd ** 2)
        c_out = (sigma - f.sigma_min) * sd / torch.sqrt(sigma ** 2 + sd ** 2)
    else:
        c_skip = sd ** 2 / (sigma ** 2 + sd ** 2)
        c_out = sigma * sd / torch.sqrt(sigma ** 2 + sd ** 2)
    return c_skip, c_out, c_in, c_noise


def default_consistency_sigmas(steps: int, f: FamilyConfig) -> list:
    """The server's default chain for `steps` consistency steps: the first `steps` of the Karras
    levels from sigma_max to sigma_min with steps + 1 points (sigma_max alone for one step)."""
    return karras_sigmas(steps + 1, f.sigma_min, f.sigma_max, f.rho)[:steps].tolist()


def pseudo_huber(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """sqrt(|a - b|^2 + c^2) - c per sample, c = 0.00054 sqrt(dim) (Song & Dhariwal 2023)."""
    d = a[0].numel()
    c = 0.00054 * math.sqrt(d)
    return (torch.sqrt(((a - b) ** 2).reshape(a.shape[0], -1).sum(-1) + c * c) - c).mean()
