"""EMA warm-up and the LR schedule follow Diffusion Policy's EMAModel and diffusers' cosine."""
import math
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "training"))

import torch  # noqa: E402
from torch import nn  # noqa: E402

from omnid_train.ema import EMAModel  # noqa: E402
from omnid_train.train import cosine_with_warmup  # noqa: E402


def test_ema_decay_warms_up_with_power_three_quarters():
    ema = EMAModel(nn.Linear(2, 2), power=0.75)
    assert ema.get_decay(0) == 0.0 and ema.get_decay(1) == 0.0
    assert math.isclose(ema.get_decay(2), 1 - 2 ** -0.75)
    assert math.isclose(ema.get_decay(1001), 1 - 1001 ** -0.75)
    assert ema.get_decay(10 ** 9) == 0.9999


def test_ema_step_mixes_parameters_with_the_current_decay():
    model = nn.Linear(2, 1)
    ema = EMAModel(model)
    with torch.no_grad():
        model.weight.fill_(1.0)
    ema.step(model)  # decay 0: copies
    assert torch.equal(ema.averaged_model.weight, model.weight)
    ema.step(model)
    with torch.no_grad():
        model.weight.fill_(3.0)
    ema.step(model)  # decay 1 - 2^-0.75
    d = 1 - 2 ** -0.75
    torch.testing.assert_close(ema.averaged_model.weight, torch.full((1, 2), d * 1.0 + (1 - d) * 3.0))


def test_lr_warms_up_linearly_then_follows_a_half_cosine_to_zero():
    f = cosine_with_warmup(10, 110)
    assert f(0) == 0.0 and f(5) == 0.5 and f(10) == 1.0
    assert math.isclose(f(60), 0.5, abs_tol=1e-12)
    assert math.isclose(f(110), 0.0, abs_tol=1e-12)
