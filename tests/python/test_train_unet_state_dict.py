"""The native U-Net's state dict equals Diffusion Policy's ConditionalUnet1D state dict."""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "training"))

import torch  # noqa: E402

from omnid_train.config import ExpertConfig  # noqa: E402
from omnid_train.policy import DiffusionPolicy  # noqa: E402
from omnid_train.unet import ConditionalUnet1D  # noqa: E402

torch.set_num_threads(1)  # small ops: one thread is faster and immune to oversubscription

# What diffusion_policy.model.diffusion.conditional_unet1d.ConditionalUnet1D(input_dim=4,
# global_cond_dim=10, diffusion_step_embed_dim=8, down_dims=[16, 32], kernel_size=3, n_groups=4,
# cond_predict_scale=True).state_dict() holds, in its order (cond_dim = 8 + 10 = 18), written out
# by hand from the reference's construction.
REFERENCE_SMALL = [
    ("mid_modules.0.blocks.0.block.0.weight", [32, 32, 3]),
    ("mid_modules.0.blocks.0.block.0.bias", [32]),
    ("mid_modules.0.blocks.0.block.1.weight", [32]),
    ("mid_modules.0.blocks.0.block.1.bias", [32]),
    ("mid_modules.0.blocks.1.block.0.weight", [32, 32, 3]),
    ("mid_modules.0.blocks.1.block.0.bias", [32]),
    ("mid_modules.0.blocks.1.block.1.weight", [32]),
    ("mid_modules.0.blocks.1.block.1.bias", [32]),
    ("mid_modules.0.cond_encoder.1.weight", [64, 18]),
    ("mid_modules.0.cond_encoder.1.bias", [64]),
    ("mid_modules.1.blocks.0.block.0.weight", [32, 32, 3]),
    ("mid_modules.1.blocks.0.block.0.bias", [32]),
    ("mid_modules.1.blocks.0.block.1.weight", [32]),
    ("mid_modules.1.blocks.0.block.1.bias", [32]),
    ("mid_modules.1.blocks.1.block.0.weight", [32, 32, 3]),
    ("mid_modules.1.blocks.1.block.0.bias", [32]),
    ("mid_modules.1.blocks.1.block.1.weight", [32]),
    ("mid_modules.1.blocks.1.block.1.bias", [32]),
    ("mid_modules.1.cond_encoder.1.weight", [64, 18]),
    ("mid_modules.1.cond_encoder.1.bias", [64]),
    ("diffusion_step_encoder.1.weight", [32, 8]),
    ("diffusion_step_encoder.1.bias", [32]),
    ("diffusion_step_encoder.3.weight", [8, 32]),
    ("diffusion_step_encoder.3.bias", [8]),
    ("up_modules.0.0.blocks.0.block.0.weight", [16, 64, 3]),
    ("up_modules.0.0.blocks.0.block.0.bias", [16]),
    ("up_modules.0.0.blocks.0.block.1.weight", [16]),
    ("up_modules.0.0.blocks.0.block.1.bias", [16]),
    ("up_modules.0.0.blocks.1.block.0.weight", [16, 16, 3]),
    ("up_modules.0.0.blocks.1.block.0.bias", [16]),
    ("up_modules.0.0.blocks.1.block.1.weight", [16]),
    ("up_modules.0.0.blocks.1.block.1.bias", [16]),
    ("up_modules.0.0.cond_encoder.1.weight", [32, 18]),
    ("up_modules.0.0.cond_encoder.1.bias", [32]),
    ("up_modules.0.0.residual_conv.weight", [16, 64, 1]),
    ("up_modules.0.0.residual_conv.bias", [16]),
    ("up_modules.0.1.blocks.0.block.0.weight", [16, 16, 3]),
    ("up_modules.0.1.blocks.0.block.0.bias", [16]),
    ("up_modules.0.1.blocks.0.block.1.weight", [16]),
    ("up_modules.0.1.blocks.0.block.1.bias", [16]),
    ("up_modules.0.1.blocks.1.block.0.weight", [16, 16, 3]),
    ("up_modules.0.1.blocks.1.block.0.bias", [16]),
    ("up_modules.0.1.blocks.1.block.1.weight", [16]),
    ("up_modules.0.1.blocks.1.block.1.bias", [16]),
    ("up_modules.0.1.cond_encoder.1.weight", [32, 18]),
    ("up_modules.0.1.cond_encoder.1.bias", [32]),
    ("up_modules.0.2.conv.weight", [16, 16, 4]),
    ("up_modules.0.2.conv.bias", [16]),
    ("down_modules.0.0.blocks.0.block.0.weight", [16, 4, 3]),
    ("down_modules.0.0.blocks.0.block.0.bias", [16]),
    ("down_modules.0.0.blocks.0.block.1.weight", [16]),
    ("down_modules.0.0.blocks.0.block.1.bias", [16]),
    ("down_modules.0.0.blocks.1.block.0.weight", [16, 16, 3]),
    ("down_modules.0.0.blocks.1.block.0.bias", [16]),
    ("down_modules.0.0.blocks.1.block.1.weight", [16]),
    ("down_modules.0.0.blocks.1.block.1.bias", [16]),
    ("down_modules.0.0.cond_encoder.1.weight", [32, 18]),
    ("down_modules.0.0.cond_encoder.1.bias", [32]),
    ("down_modules.0.0.residual_conv.weight", [16, 4, 1]),
    ("down_modules.0.0.residual_conv.bias", [16]),
    ("down_modules.0.1.blocks.0.block.0.weight", [16, 16, 3]),
    ("down_modules.0.1.blocks.0.block.0.bias", [16]),
    ("down_modules.0.1.blocks.0.block.1.weight", [16]),
    ("down_modules.0.1.blocks.0.block.1.bias", [16]),
    ("down_modules.0.1.blocks.1.block.0.weight", [16, 16, 3]),
    ("down_modules.0.1.blocks.1.block.0.bias", [16]),
    ("down_modules.0.1.blocks.1.block.1.weight", [16]),
    ("down_modules.0.1.blocks.1.block.1.bias", [16]),
    ("down_modules.0.1.cond_encoder.1.weight", [32, 18]),
    ("down_modules.0.1.cond_encoder.1.bias", [32]),
    ("down_modules.0.2.conv.weight", [16, 16, 3]),
    ("down_modules.0.2.conv.bias", [16]),
    ("down_modules.1.0.blocks.0.block.0.weight", [32, 16, 3]),
    ("down_modules.1.0.blocks.0.block.0.bias", [32]),
    ("down_modules.1.0.blocks.0.block.1.weight", [32]),
    ("down_modules.1.0.blocks.0.block.1.bias", [32]),
    ("down_modules.1.0.blocks.1.block.0.weight", [32, 32, 3]),
    ("down_modules.1.0.blocks.1.block.0.bias", [32]),
    ("down_modules.1.0.blocks.1.block.1.weight", [32]),
    ("down_modules.1.0.blocks.1.block.1.bias", [32]),
    ("down_modules.1.0.cond_encoder.1.weight", [64, 18]),
    ("down_modules.1.0.cond_encoder.1.bias", [64]),
    ("down_modules.1.0.residual_conv.weight", [32, 16, 1]),
    ("down_modules.1.0.residual_conv.bias", [32]),
    ("down_modules.1.1.blocks.0.block.0.weight", [32, 32, 3]),
    ("down_modules.1.1.blocks.0.block.0.bias", [32]),
    ("down_modules.1.1.blocks.0.block.1.weight", [32]),
    ("down_modules.1.1.blocks.0.block.1.bias", [32]),
    ("down_modules.1.1.blocks.1.block.0.weight", [32, 32, 3]),
    ("down_modules.1.1.blocks.1.block.0.bias", [32]),
    ("down_modules.1.1.blocks.1.block.1.weight", [32]),
    ("down_modules.1.1.blocks.1.block.1.bias", [32]),
    ("down_modules.1.1.cond_encoder.1.weight", [64, 18]),
    ("down_modules.1.1.cond_encoder.1.bias", [64]),
    ("final_conv.0.block.0.weight", [16, 16, 3]),
    ("final_conv.0.block.0.bias", [16]),
    ("final_conv.0.block.1.weight", [16]),
    ("final_conv.0.block.1.bias", [16]),
    ("final_conv.1.weight", [4, 16, 1]),
    ("final_conv.1.bias", [4]),
]


def small_unet():
    return ConditionalUnet1D(input_dim=4, global_cond_dim=10, diffusion_step_embed_dim=8, down_dims=[16, 32],
                             kernel_size=3, n_groups=4, cond_predict_scale=True)


def test_state_dict_names_shapes_and_order_equal_the_reference():
    got = [(k, list(v.shape)) for k, v in small_unet().state_dict().items()]
    assert got == REFERENCE_SMALL


def test_reference_checkpoint_loads_strictly_and_drives_the_network():
    torch.manual_seed(0)
    dp_checkpoint = {k: torch.randn(shape) * 0.1 for k, shape in REFERENCE_SMALL}
    net = small_unet()
    net.load_state_dict(dp_checkpoint, strict=True)
    out = net(torch.randn(3, 8, 4), torch.tensor([0, 5, 99]), global_cond=torch.randn(3, 10))
    assert out.shape == (3, 8, 4) and torch.isfinite(out).all()


def test_final_conv_block_uses_eight_groups_like_the_reference():
    assert small_unet().final_conv[0].block[1].num_groups == 8


def test_expert_stores_the_unet_under_one_prefix():
    cfg = ExpertConfig(modality="state", proprio_dim=4)
    cfg.normalization = {"action": {"min": [-1] * 4, "max": [1] * 4}, "proprio": {"min": [-1] * 4, "max": [1] * 4},
                         "extra": {}}
    model = DiffusionPolicy(cfg)
    sd = model.state_dict()
    unet_keys = [k[len("noise_pred_net."):] for k in sd if k.startswith("noise_pred_net.")]
    assert unet_keys == list(model.noise_pred_net.state_dict().keys())
    assert all(k.startswith(("noise_pred_net.", "obs_encoder.")) for k in sd)
    # A bare DP network's state dict loads under the prefix without renaming.
    bare = ConditionalUnet1D(4, model.cond_dim, 64, [32, 64, 128], 5, 8, True).state_dict()
    model.load_state_dict({**{"noise_pred_net." + k: v for k, v in bare.items()},
                           **{k: v for k, v in sd.items() if k.startswith("obs_encoder.")}}, strict=True)
