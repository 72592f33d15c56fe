"""The DDPM schedule matches diffusers' squaredcos_cap_v2 formulas, computed independently."""
import math
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "training"))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from omnid_train.schedule import DDPMSchedule, ScheduleConfig  # noqa: E402


def independent_betas(n=100, max_beta=0.999):
    t = np.arange(n + 1, dtype=np.float64) / n
    abar = np.cos((t + 0.008) / 1.008 * np.pi / 2) ** 2
    return np.minimum(1.0 - abar[1:] / abar[:-1], max_beta)


def test_squaredcos_betas_and_alphas_cumprod_match_an_independent_computation():
    s = DDPMSchedule(ScheduleConfig())
    ref = independent_betas().astype(np.float32)
    np.testing.assert_allclose(s.betas.numpy(), ref, rtol=1e-6, atol=0)
    acp = np.cumprod(1.0 - ref.astype(np.float64))
    np.testing.assert_allclose(s.alphas_cumprod.numpy(), acp, rtol=1e-5, atol=1e-9)
    assert s.betas.dtype == torch.float32 and s.alphas_cumprod.dtype == torch.float32


def test_last_beta_is_capped_and_values_are_monotone():
    s = DDPMSchedule()
    assert s.betas[-1].item() == np.float32(0.999)
    assert torch.all(s.betas[1:] >= s.betas[:-1])
    assert math.isclose(s.betas[0].item(), 1 - math.cos((0.01 + 0.008) / 1.008 * math.pi / 2) ** 2
                        / math.cos(0.008 / 1.008 * math.pi / 2) ** 2, rel_tol=1e-6)


def test_linear_schedule_is_linspace():
    s = DDPMSchedule(ScheduleConfig(beta_schedule="linear"))
    np.testing.assert_allclose(s.betas.numpy(), np.linspace(1e-4, 0.02, 100), rtol=1e-5)


def test_add_noise_is_sqrt_abar_mix():
    s = DDPMSchedule()
    x0, eps = torch.randn(3, 16, 4), torch.randn(3, 16, 4)
    t = torch.tensor([0, 42, 99])
    xt = s.add_noise(x0, eps, t)
    for i in range(3):
        a = s.alphas_cumprod[t[i]].item()
        torch.testing.assert_close(xt[i], math.sqrt(a) * x0[i] + math.sqrt(1 - a) * eps[i])


def test_ddpm_step_at_t0_returns_the_clipped_x0_estimate():
    s = DDPMSchedule()
    xt, eps = torch.randn(2, 16, 4) * 3, torch.randn(2, 16, 4)
    a = s.alphas_cumprod[0]
    x0 = ((xt - (1 - a).sqrt() * eps) / a.sqrt()).clamp(-1, 1)
    torch.testing.assert_close(s.step(eps, 0, xt), x0)
