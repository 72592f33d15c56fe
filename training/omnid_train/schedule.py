"""DDPM noise schedule with the semantics of diffusers' DDPMScheduler (as Diffusion Policy trains).

Only what training and the Python reference sampler need: betas, alphas_cumprod, add_noise and one
DDPM step (variance_type fixed_small, clip_sample). The server owns the production samplers.
"""
import math
from dataclasses import asdict, dataclass

import torch


@dataclass
class ScheduleConfig:
    num_train_timesteps: int = 100
    beta_schedule: str = "squaredcos_cap_v2"  # or "linear", "scaled_linear"
    beta_start: float = 0.0001  # linear / scaled_linear only
    beta_end: float = 0.02
    prediction_type: str = "epsilon"
    clip_sample: bool = True
    clip_sample_range: float = 1.0
    variance_type: str = "fixed_small"

    def to_dict(self):
        return asdict(self)


def betas_for_alpha_bar(num_steps: int, max_beta: float = 0.999) -> torch.Tensor:
    """beta_i = min(1 - abar((i+1)/N) / abar(i/N), max_beta), abar(t) = cos((t+0.008)/1.008*pi/2)^2.

    Computed in Python floats (double) and rounded to float32 once, as diffusers does.
    """
    def alpha_bar(t):
        return math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2

    betas = [min(1 - alpha_bar((i + 1) / num_steps) / alpha_bar(i / num_steps), max_beta)
             for i in range(num_steps)]
    return torch.tensor(betas, dtype=torch.float32)


class DDPMSchedule:
    def __init__(self, config: ScheduleConfig = ScheduleConfig()):
        self.config = config
        n = config.num_train_timesteps
        if config.beta_schedule == "squaredcos_cap_v2":
            self.betas = betas_for_alpha_bar(n)
        elif config.beta_schedule == "linear":
            self.betas = torch.linspace(config.beta_start, config.beta_end, n, dtype=torch.float32)
        elif config.beta_schedule == "scaled_linear":
            self.betas = torch.linspace(config.beta_start ** 0.5, config.beta_end ** 0.5, n,
                                        dtype=torch.float32) ** 2
        else:
            raise ValueError(f"unknown beta_schedule {config.beta_schedule!r}")
        if config.prediction_type != "epsilon":
            raise ValueError("omnid_train trains epsilon prediction only")
        self.alphas = 1.0 - self.betas
        # float32 cumulative product, as torch.cumprod in diffusers.
        self.alphas_cumprod = torch.cumprod(self.alphas, dim=0)

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) noise, t (B,) integer."""
        acp = self.alphas_cumprod.to(x0.device)[t]
        shape = (-1,) + (1,) * (x0.dim() - 1)
        return acp.sqrt().reshape(shape) * x0 + (1 - acp).sqrt().reshape(shape) * noise

    def step(self, eps: torch.Tensor, t: int, x_t: torch.Tensor,
             generator: torch.Generator = None) -> torch.Tensor:
        """One DDPM reverse step with all train timesteps (diffusers DDPMScheduler.step)."""
        acp_t = self.alphas_cumprod[t]
        acp_prev = self.alphas_cumprod[t - 1] if t > 0 else torch.tensor(1.0)
        beta_prod_t = 1 - acp_t
        current_alpha_t = acp_t / acp_prev
        current_beta_t = 1 - current_alpha_t
        x0 = (x_t - beta_prod_t.sqrt() * eps) / acp_t.sqrt()
        if self.config.clip_sample:
            r = self.config.clip_sample_range
            x0 = x0.clamp(-r, r)
        coef_x0 = acp_prev.sqrt() * current_beta_t / beta_prod_t
        coef_xt = current_alpha_t.sqrt() * (1 - acp_prev) / beta_prod_t
        mean = coef_x0 * x0 + coef_xt * x_t
        if t > 0:
            variance = ((1 - acp_prev) / (1 - acp_t) * current_beta_t).clamp(min=1e-20)
            noise = torch.randn(x_t.shape, generator=generator, dtype=x_t.dtype)
            mean = mean + variance.sqrt() * noise
        return mean
