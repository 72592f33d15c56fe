"""Each modality's expert: input conventions and the shapes of encode and predict."""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "training"))

import pytest  # noqa: E402
import torch  # noqa: E402

from omnid_train.config import ExpertConfig  # noqa: E402
from omnid_train.normalize import scale_offset  # noqa: E402
from omnid_train.policy import DiffusionPolicy, crop_images  # noqa: E402

torch.set_num_threads(1)  # small ops: one thread is faster and immune to oversubscription

NORM = {"action": {"min": [-0.02, -0.02, -0.02, -1.0], "max": [0.02, 0.02, 0.02, 1.0]},
        "proprio": {"min": [-0.2, -0.2, 0.0, -1.0], "max": [0.2, 0.2, 0.3, 1.0]},
        "extra": {"object": {"min": [-0.2, -0.2, 0.04], "max": [0.2, 0.2, 0.3]}}}
CAMERAS = {"state": [], "rgb": ["front", "wrist"], "depth": ["front"], "pointcloud": ["front", "side"]}


def make(modality):
    cfg = ExpertConfig(modality=modality, cameras=CAMERAS[modality], extra_dims={"object": 3},
                       normalization=NORM)
    if modality == "state":
        cfg.lowdim.extra_keys = ["object"]
    cfg.rgb.image_height = cfg.rgb.image_width = 36
    cfg.rgb.crop_height = cfg.rgb.crop_width = 32
    cfg.pointcloud.num_points = 64
    torch.manual_seed(0)
    return DiffusionPolicy(cfg).eval()


def observations(model, b):
    c = model.cfg
    t = c.n_obs_steps
    obs = {"proprio": torch.rand(b, t, 4), "object": torch.rand(b, t, 3)}
    for cam in c.cameras:
        obs[f"{cam}_rgb"] = torch.randint(0, 256, (b, t, c.rgb.image_height, c.rgb.image_width, 3), dtype=torch.uint8)
    obs["pointcloud"] = torch.rand(b, t, c.pointcloud.num_points, 3)
    return obs


@pytest.mark.parametrize("modality,step_dim", [("state", 64), ("rgb", 64 * 2 + 64), ("depth", 64 + 64),
                                               ("pointcloud", 64 + 64)])
def test_encode_then_predict_shapes(modality, step_dim):
    model = make(modality)
    b = 3
    obs = observations(model, b)
    with torch.no_grad():
        cond = model.encode(obs)
        assert cond.shape == (b, 2 * step_dim) and model.cond_dim == 2 * step_dim
        x = torch.randn(b, 16, 4)
        t = torch.tensor([0, 50, 99])
        eps = model.predict(x, t, cond)
        assert eps.shape == (b, 16, 4)
        torch.testing.assert_close(model.predict_epsilon(obs, x, t), eps)


def test_reference_sampler_returns_a_chunk_in_robot_units():
    model = make("state")
    with torch.no_grad():
        actions = model.sample(observations(model, 1), torch.Generator().manual_seed(0))
    assert actions.shape == (1, 16, 4) and torch.isfinite(actions).all()
    assert actions[..., 3].abs().max() <= 1.0 + 1e-6  # clip_sample keeps x0 inside the training range


def test_rows_are_encoded_independently():
    model = make("rgb")
    obs = observations(model, 4)
    with torch.no_grad():
        full = model.encode(obs)
        one = model.encode({k: v[2:3] for k, v in obs.items()})
    torch.testing.assert_close(full[2:3], one, rtol=1e-5, atol=1e-5)


def test_condition_is_steps_concatenated_oldest_first():
    model = make("state")
    obs = observations(model, 2)
    with torch.no_grad():
        cond = model.encode(obs)
        first = model.encode({k: torch.cat([v[:, :1]] * 2, dim=1) for k, v in obs.items()})
    torch.testing.assert_close(cond[:, :64], first[:, :64])


def test_centre_crop_offsets_and_random_crop_bounds():
    img = torch.arange(10 * 10).reshape(1, 10, 10, 1).repeat(50, 1, 1, 3)
    c = crop_images(img, 6, 7, random=False)
    assert c[0, 0, 0, 0].item() == 2 * 10 + 1  # top (10-6)//2 = 2, left (10-7)//2 = 1
    r = crop_images(img, 6, 7, random=True, generator=torch.Generator().manual_seed(0))
    tops, lefts = r[:, 0, 0, 0] // 10, r[:, 0, 0, 0] % 10
    assert tops.min() == 0 and tops.max() == 4 and lefts.min() == 0 and lefts.max() == 3
    torch.testing.assert_close(r[:, 1:, :, 0] - r[:, :-1, :, 0], torch.full((50, 5, 7), 10))


def test_eval_mode_crops_at_the_centre_and_train_mode_randomly():
    model = make("rgb")
    obs = observations(model, 2)
    with torch.no_grad():
        a, b = model.encode(obs), model.encode(obs)
        torch.testing.assert_close(a, b)
        model.train()
        c = model.encode(obs, torch.Generator().manual_seed(1))
    assert not torch.allclose(a, c)


def test_min_max_normalization_maps_limits_to_minus_one_and_one():
    scale, offset = scale_offset({"min": [0.0, -2.0, 5.0], "max": [1.0, 2.0, 5.0]})
    x = torch.tensor([[0.0, -2.0, 5.0], [1.0, 2.0, 5.0]])
    torch.testing.assert_close(x * scale + offset, torch.tensor([[-1.0, -1.0, 0.0], [1.0, 1.0, 0.0]]))
    model = make("state")
    a = torch.tensor([[[-0.02, 0.0, 0.02, 1.0]]])
    torch.testing.assert_close(model.normalize_action(a), torch.tensor([[[-1.0, 0.0, 1.0, 1.0]]]))
    torch.testing.assert_close(model.unnormalize_action(model.normalize_action(a)), a)


def masked_model(labels=2, dropout=0.0):
    cfg = ExpertConfig(modality="rgb", cameras=["front"], normalization=NORM)
    cfg.rgb.image_height = cfg.rgb.image_width = 36
    cfg.rgb.crop_height = cfg.rgb.crop_width = 32
    cfg.rgb.mask_labels, cfg.rgb.mask_dropout = labels, dropout
    torch.manual_seed(0)
    return DiffusionPolicy(cfg).eval()


def test_a_mask_expert_reads_one_hot_labels_beside_the_colours():
    m = masked_model()
    assert m.obs_encoder.rgb["front"].backbone.conv1.in_channels == 5
    obs = {"proprio": torch.rand(2, 2, 4),
           "front_rgb": torch.randint(0, 256, (2, 2, 36, 36, 3), dtype=torch.uint8),
           "front_mask": torch.zeros(2, 2, 36, 36, dtype=torch.uint8)}
    base = m.encode(obs)
    # A label the expert does not know (3) counts as background; a known one changes the features.
    obs["front_mask"][:, :, 10:20, 10:20] = 3
    assert torch.equal(m.encode(obs), base)
    obs["front_mask"][:, :, 10:20, 10:20] = 1
    assert not torch.allclose(m.encode(obs), base)
    with pytest.raises(ValueError, match="front_mask: this expert reads semantic masks"):
        m.encode({k: v for k, v in obs.items() if k != "front_mask"})
    with pytest.raises(ValueError, match=r"front_mask: expected \(2, 2, 36, 36\)"):
        m.encode(dict(obs, front_mask=obs["front_mask"][:, :, :30]))


def test_mask_dropout_blanks_labels_in_training_only():
    m = masked_model(labels=1, dropout=1.0)
    obs = {"front_mask": torch.ones(4, 2, 36, 36, dtype=torch.uint8)}
    g = torch.Generator().manual_seed(0)
    m.train()
    assert m.obs_encoder.mask_channels(obs, "front", 4, 2, g).sum() == 0
    m.eval()
    assert m.obs_encoder.mask_channels(obs, "front", 4, 2, g).sum() == 8 * 36 * 36


def test_rgb_dropout_blanks_the_colours_in_training_and_keeps_the_masks():
    m = masked_model(labels=2)
    obs = {"proprio": torch.rand(4, 2, 4),
           "front_rgb": torch.randint(0, 256, (4, 2, 36, 36, 3), dtype=torch.uint8),
           "front_mask": torch.randint(0, 3, (4, 2, 36, 36), dtype=torch.uint8)}
    black = dict(obs, front_rgb=torch.zeros_like(obs["front_rgb"]))
    m.train()

    def enc(o, p):
        m.cfg.rgb.rgb_dropout = p
        return m.encode(o, torch.Generator().manual_seed(3))
    # every frame blanked: the colours do not matter, the masks still do
    torch.testing.assert_close(enc(obs, 1.0), enc(black, 1.0))
    assert not torch.allclose(enc(dict(obs, front_mask=torch.zeros_like(obs["front_mask"])), 1.0), enc(obs, 1.0))
    assert not torch.allclose(enc(obs, 0.0), enc(black, 0.0))
    # at inference nothing is blanked
    m.eval()
    m.cfg.rgb.rgb_dropout = 1.0
    assert not torch.allclose(m.encode(obs), m.encode(black))


def test_widening_a_warm_start_keeps_the_rgb_experts_predictions():
    from omnid_train.train import widen_inputs
    cfg = ExpertConfig(modality="rgb", cameras=["front"], normalization=NORM)
    cfg.rgb.image_height = cfg.rgb.image_width = 36
    cfg.rgb.crop_height = cfg.rgb.crop_width = 32
    torch.manual_seed(1)
    src = DiffusionPolicy(cfg).eval()
    wide = masked_model(labels=2)
    wide.load_state_dict(widen_inputs(src.state_dict(), wide.state_dict()), strict=True)
    obs = {"proprio": torch.rand(2, 2, 4),
           "front_rgb": torch.randint(0, 256, (2, 2, 36, 36, 3), dtype=torch.uint8),
           "front_mask": torch.randint(0, 3, (2, 2, 36, 36), dtype=torch.uint8)}
    torch.testing.assert_close(wide.encode(obs), src.encode(obs), rtol=0, atol=1e-6)


def test_the_transformer_backbone_has_the_unets_interface():
    cfg = ExpertConfig(modality="state", normalization=NORM, backbone="transformer")
    cfg.transformer.n_emb, cfg.transformer.n_layer = 32, 2
    torch.manual_seed(0)
    m = DiffusionPolicy(cfg).eval()
    cond = m.encode({"proprio": torch.rand(3, 2, 4)})
    x = torch.randn(3, 16, 4)
    # adaLN-Zero: untrained, every block is the identity and the output is zero.
    assert torch.count_nonzero(m.predict(x, torch.tensor([1, 2, 3]), cond)) == 0
    with torch.no_grad():
        for p in m.parameters():
            p.add_(torch.randn_like(p) * 0.05)
    eps = m.predict(x, torch.tensor([1, 2, 3]), cond)
    assert eps.shape == (3, 16, 4)
    # Rows are independent, and every chunk step sees every other (no causal mask).
    torch.testing.assert_close(m.predict(x[1:2], torch.tensor([2]), cond[1:2]), eps[1:2])
    x2 = x.clone()
    x2[0, -1] += 1.0
    assert not torch.allclose(m.predict(x2, torch.tensor([1, 2, 3]), cond)[0, 0], eps[0, 0])
    with pytest.raises(ValueError, match="divisible by n_head"):
        cfg.transformer.n_head = 5
        DiffusionPolicy(cfg)


def hires_model(k=2):
    cfg = ExpertConfig(modality="rgb", cameras=["front"], normalization=NORM)
    cfg.rgb.image_height = cfg.rgb.image_width = 36
    cfg.rgb.crop_height = cfg.rgb.crop_width = 32
    cfg.rgb.hires_factor = k
    torch.manual_seed(0)
    return DiffusionPolicy(cfg).eval()


def test_a_dual_resolution_expert_reads_both_views_and_starts_as_its_low_resolution_self():
    m = hires_model()
    hi = torch.randint(0, 256, (2, 2, 72, 72, 3), dtype=torch.uint8)
    obs = {"proprio": torch.rand(2, 2, 4), "front_rgb": torch.randint(0, 256, (2, 2, 36, 36, 3), dtype=torch.uint8),
           "front_rgb_hi": hi}
    base = m.encode(obs)
    # The lateral starts at zero: the high-resolution view does not matter yet ...
    assert torch.equal(m.encode(dict(obs, front_rgb_hi=torch.zeros_like(hi))), base)
    with torch.no_grad():
        m.obs_encoder.rgb["front"].lateral.weight.normal_()
    # ... and once trained it does.
    assert not torch.allclose(m.encode(dict(obs, front_rgb_hi=torch.zeros_like(hi))), m.encode(obs))
    with pytest.raises(ValueError, match="front_rgb_hi: this expert reads each camera at 2x"):
        m.encode({k: v for k, v in obs.items() if k != "front_rgb_hi"})


def test_dual_resolution_crops_the_same_part_of_both_views():
    lo = torch.arange(8 * 8).reshape(1, 8, 8, 1).repeat(5, 1, 1, 1)
    hi = lo.repeat_interleave(2, dim=1).repeat_interleave(2, dim=2)  # each pixel a 2x2 block
    g = torch.Generator().manual_seed(3)
    a, b = crop_images(lo, 6, 6, True, g, hires=hi, factor=2)
    assert b.shape == (5, 12, 12, 1)
    assert torch.equal(b[:, ::2, ::2], a)


def test_a_crop_whose_maps_do_not_match_is_refused():
    cfg = ExpertConfig(modality="rgb", cameras=["front"], normalization=NORM)
    cfg.rgb.hires_factor = 2  # the default 76 crop: a 10 map, and 152 gives 19, not 20
    with pytest.raises(ValueError, match="take a crop divisible by 8"):
        DiffusionPolicy(cfg)


def test_the_dataset_downsamples_high_resolution_demos_by_block_means():
    import numpy as np
    from omnid_train.dataset import downsample
    img = np.zeros((1, 4, 4, 3), np.uint8)
    img[0, :2, :2] = [[10, 20, 30], [11, 21, 31]]
    img[0, 2:, 2:] = 255
    d = downsample(img, 2)
    assert d.shape == (1, 2, 2, 3)
    assert d[0, 0, 0].tolist() == [11, 21, 31] and d[0, 1, 1].tolist() == [255] * 3 and d[0, 0, 1].tolist() == [0] * 3


def test_an_rgb_expert_widened_to_dual_resolution_keeps_its_weights_and_its_prediction():
    """--init-from lift_rgb --hires-factor 2: every source weight is kept, the new high path keeps
    its initialization with the lateral at zero, so the high view does not matter yet. (The
    encoding is near the source's, not equal: the spatial softmax runs on the upsampled map, whose
    keypoint grid is finer.)"""
    from omnid_train.train import widen_inputs
    cfg = ExpertConfig(modality="rgb", cameras=["front"], normalization=NORM)
    cfg.rgb.image_height = cfg.rgb.image_width = 36
    cfg.rgb.crop_height = cfg.rgb.crop_width = 32
    torch.manual_seed(1)
    src = DiffusionPolicy(cfg).eval()
    dual = hires_model()
    dual.load_state_dict(widen_inputs(src.state_dict(), dual.state_dict()), strict=True)
    obs = {"proprio": torch.rand(2, 2, 4), "front_rgb": torch.randint(0, 256, (2, 2, 36, 36, 3), dtype=torch.uint8)}
    hi = torch.randint(0, 256, (2, 2, 72, 72, 3), dtype=torch.uint8)
    sd, wide = src.state_dict(), dual.state_dict()
    assert all(torch.equal(sd[k], wide[k]) for k in sd)
    new = [k for k in wide if k not in sd]
    assert new and all(".hires." in k or ".lateral." in k for k in new)
    base = dual.encode(dict(obs, front_rgb_hi=hi))
    assert torch.equal(dual.encode(dict(obs, front_rgb_hi=torch.zeros_like(hi))), base)


def test_a_dual_resolution_expert_trains_a_step_at_the_served_size():
    """An 84/168 dual expert's backward pass (torch 1.13 aborted on the channels-last high view)."""
    cfg = ExpertConfig(modality="rgb", cameras=["front"], normalization=NORM)
    cfg.rgb.crop_height = cfg.rgb.crop_width = 80
    cfg.rgb.hires_factor = 2
    torch.manual_seed(0)
    m = DiffusionPolicy(cfg).train()
    obs = {"proprio": torch.rand(2, 2, 4), "front_rgb": torch.randint(0, 256, (2, 2, 84, 84, 3), dtype=torch.uint8),
           "front_rgb_hi": torch.randint(0, 256, (2, 2, 168, 168, 3), dtype=torch.uint8)}
    loss = m.loss(obs, torch.rand(2, cfg.horizon, 4) * 2 - 1)
    loss.backward()
    assert torch.isfinite(loss) and m.obs_encoder.rgb["front"].lateral.weight.grad.abs().sum() > 0
