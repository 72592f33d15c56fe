"""Exponential moving average of weights with Diffusion Policy's EMAModel warm-up.

decay(step) = 0 for step <= 0, else clamp(1 - (1 + step / inv_gamma) ** -power, min_value,
max_value), with step = optimization_step - update_after_step - 1. Parameters that do not require
grad are copied.
"""
import copy

import torch
from torch import nn


class EMAModel:
    def __init__(self, model: nn.Module, update_after_step: int = 0, inv_gamma: float = 1.0,
                 power: float = 0.75, min_value: float = 0.0, max_value: float = 0.9999):
        self.averaged_model = copy.deepcopy(model)
        self.averaged_model.eval()
        self.averaged_model.requires_grad_(False)
        self.update_after_step = update_after_step
        self.inv_gamma = inv_gamma
        self.power = power
        self.min_value = min_value
        self.max_value = max_value
        self.decay = 0.0
        self.optimization_step = 0

    def get_decay(self, optimization_step: int) -> float:
        step = max(0, optimization_step - self.update_after_step - 1)
        if step <= 0:
            return 0.0
        value = 1 - (1 + step / self.inv_gamma) ** -self.power
        return max(self.min_value, min(value, self.max_value))

    @torch.no_grad()
    def step(self, model: nn.Module) -> None:
        self.decay = self.get_decay(self.optimization_step)
        for p, ema_p in zip(model.parameters(), self.averaged_model.parameters()):
            if p.requires_grad:
                ema_p.mul_(self.decay).add_(p.detach(), alpha=1 - self.decay)
            else:
                ema_p.copy_(p.detach())
        self.optimization_step += 1

    def state_dict(self) -> dict:
        return {"model": self.averaged_model.state_dict(), "optimization_step": self.optimization_step,
                "decay": self.decay}

    def load_state_dict(self, d: dict) -> None:
        self.averaged_model.load_state_dict(d["model"])
        self.optimization_step = d["optimization_step"]
        self.decay = d["decay"]
