"""A stand-in for LeRobot's DiffusionPolicy, for the importer's tests: modules laid out as LeRobot's
modeling_diffusion.py lays them out (so their state dict has LeRobot's parameter names), its eval
forward, its normalization formulas, and a writer for both checkpoint layouts (statistics inside
model.safetensors, or policy_preprocessor / policy_postprocessor files with state files).

The importer (omnid_train.import_lerobot) is written separately; these tests compare the two.
"""
import json
import math
import os
from typing import Dict

import numpy as np
import torch
import torch.nn.functional as F
import torchvision
from torch import nn

from omnid_train.safetensors_format import save_file

EPS = 1e-8


class DiffusionSinusoidalPosEmb(nn.Module):
    def __init__(self, dim):
        super().__init__()
        self.dim = dim

    def forward(self, x):
        half = self.dim // 2
        emb = math.log(10000) / (half - 1)
        emb = torch.exp(torch.arange(half) * -emb)
        emb = x.unsqueeze(-1) * emb.unsqueeze(0)
        return torch.cat((emb.sin(), emb.cos()), dim=-1)


class DiffusionConv1dBlock(nn.Module):
    def __init__(self, cin, cout, kernel_size, n_groups=8):
        super().__init__()
        k = kernel_size
        self.block = nn.Sequential(nn.Conv1d(cin, cout, k, padding=k // 2), nn.GroupNorm(n_groups, cout), nn.Mish())

    def forward(self, x):
        return self.block(x)


class DiffusionConditionalResidualBlock1d(nn.Module):
    def __init__(self, cin, cout, cond_dim, kernel_size=3, n_groups=8, use_film_scale_modulation=False):
        super().__init__()
        self.use_film_scale_modulation = use_film_scale_modulation
        self.out_channels = cout
        self.conv1 = DiffusionConv1dBlock(cin, cout, kernel_size, n_groups=n_groups)
        cond_channels = cout * 2 if use_film_scale_modulation else cout
        self.cond_encoder = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, cond_channels))
        self.conv2 = DiffusionConv1dBlock(cout, cout, kernel_size, n_groups=n_groups)
        self.residual_conv = nn.Conv1d(cin, cout, 1) if cin != cout else nn.Identity()

    def forward(self, x, cond):
        out = self.conv1(x)
        embed = self.cond_encoder(cond).unsqueeze(-1)
        if self.use_film_scale_modulation:
            out = embed[:, :self.out_channels] * out + embed[:, self.out_channels:]
        else:
            out = out + embed
        return self.conv2(out) + self.residual_conv(x)


class DiffusionConditionalUnet1d(nn.Module):
    def __init__(self, c, action_dim, global_cond_dim):
        super().__init__()
        d = c["diffusion_step_embed_dim"]
        self.diffusion_step_encoder = nn.Sequential(DiffusionSinusoidalPosEmb(d), nn.Linear(d, d * 4), nn.Mish(),
                                                    nn.Linear(d * 4, d))
        cond_dim = d + global_cond_dim
        dims = c["down_dims"]
        in_out = [(action_dim, dims[0])] + list(zip(dims[:-1], dims[1:]))
        kw = {"cond_dim": cond_dim, "kernel_size": c["kernel_size"], "n_groups": c["n_groups"],
              "use_film_scale_modulation": c["use_film_scale_modulation"]}
        self.down_modules = nn.ModuleList([])
        for ind, (dim_in, dim_out) in enumerate(in_out):
            is_last = ind >= len(in_out) - 1
            self.down_modules.append(nn.ModuleList([
                DiffusionConditionalResidualBlock1d(dim_in, dim_out, **kw),
                DiffusionConditionalResidualBlock1d(dim_out, dim_out, **kw),
                nn.Conv1d(dim_out, dim_out, 3, 2, 1) if not is_last else nn.Identity()]))
        self.mid_modules = nn.ModuleList([DiffusionConditionalResidualBlock1d(dims[-1], dims[-1], **kw),
                                          DiffusionConditionalResidualBlock1d(dims[-1], dims[-1], **kw)])
        self.up_modules = nn.ModuleList([])
        for ind, (dim_out, dim_in) in enumerate(reversed(in_out[1:])):
            is_last = ind >= len(in_out) - 1
            self.up_modules.append(nn.ModuleList([
                DiffusionConditionalResidualBlock1d(dim_in * 2, dim_out, **kw),
                DiffusionConditionalResidualBlock1d(dim_out, dim_out, **kw),
                nn.ConvTranspose1d(dim_out, dim_out, 4, 2, 1) if not is_last else nn.Identity()]))
        self.final_conv = nn.Sequential(DiffusionConv1dBlock(dims[0], dims[0], kernel_size=c["kernel_size"]),
                                        nn.Conv1d(dims[0], action_dim, 1))

    def forward(self, x, timestep, global_cond):
        x = x.permute(0, 2, 1)
        feature = torch.cat([self.diffusion_step_encoder(timestep), global_cond], axis=-1)
        skips = []
        for resnet, resnet2, downsample in self.down_modules:
            x = resnet2(resnet(x, feature), feature)
            skips.append(x)
            x = downsample(x)
        for mid in self.mid_modules:
            x = mid(x, feature)
        for resnet, resnet2, upsample in self.up_modules:
            x = torch.cat((x, skips.pop()), dim=1)
            x = upsample(resnet2(resnet(x, feature), feature))
        return self.final_conv(x).permute(0, 2, 1)


class SpatialSoftmax(nn.Module):
    def __init__(self, input_shape, num_kp):
        super().__init__()
        self._in_c, self._in_h, self._in_w = input_shape
        self.nets = nn.Conv2d(self._in_c, num_kp, kernel_size=1)
        self._out_c = num_kp
        pos_x, pos_y = np.meshgrid(np.linspace(-1.0, 1.0, self._in_w), np.linspace(-1.0, 1.0, self._in_h))
        pos_x = torch.from_numpy(pos_x.reshape(self._in_h * self._in_w, 1)).float()
        pos_y = torch.from_numpy(pos_y.reshape(self._in_h * self._in_w, 1)).float()
        self.register_buffer("pos_grid", torch.cat([pos_x, pos_y], dim=1))

    def forward(self, features):
        features = self.nets(features).reshape(-1, self._in_h * self._in_w)
        return (F.softmax(features, dim=-1) @ self.pos_grid).view(-1, self._out_c, 2)


class DiffusionRgbEncoder(nn.Module):
    def __init__(self, c, image_shape):
        super().__init__()
        self.center_crop = torchvision.transforms.CenterCrop(c["crop_shape"]) if c.get("crop_shape") else None
        backbone = getattr(torchvision.models, c["vision_backbone"])(weights=None)
        self.backbone = nn.Sequential(*(list(backbone.children())[:-2]))
        if c["use_group_norm"]:
            def swap(m):
                for name, child in m.named_children():
                    if isinstance(child, nn.BatchNorm2d):
                        setattr(m, name, nn.GroupNorm(child.num_features // 16, child.num_features))
                    else:
                        swap(child)
            swap(self.backbone)
        hw = c["crop_shape"] or image_shape[1:]
        with torch.no_grad():
            fm = self.backbone(torch.zeros(1, image_shape[0], *hw)).shape[1:]
        k = c["spatial_softmax_num_keypoints"]
        self.pool = SpatialSoftmax(tuple(fm), num_kp=k)
        self.feature_dim = k * 2
        self.out = nn.Linear(k * 2, self.feature_dim)
        self.relu = nn.ReLU()

    def forward(self, x):
        if self.center_crop is not None:
            x = self.center_crop(x)
        return self.relu(self.out(torch.flatten(self.pool(self.backbone(x)), start_dim=1)))


class DiffusionModel(nn.Module):
    def __init__(self, c, images, state_dim, env_dim, action_dim, image_shape):
        super().__init__()
        self.c, self.images = c, images
        g = state_dim + env_dim
        if images:
            if c["use_separate_rgb_encoder_per_camera"]:
                self.rgb_encoder = nn.ModuleList([DiffusionRgbEncoder(c, image_shape) for _ in images])
                g += self.rgb_encoder[0].feature_dim * len(images)
            else:
                self.rgb_encoder = DiffusionRgbEncoder(c, image_shape)
                g += self.rgb_encoder.feature_dim * len(images)
        self.env_dim = env_dim
        self.unet = DiffusionConditionalUnet1d(c, action_dim, g * c["n_obs_steps"])

    def global_cond(self, batch):
        b, s = batch["observation.state"].shape[:2]
        feats = [batch["observation.state"]]
        if self.images:
            imgs = torch.stack([batch[k] for k in self.images], dim=-4)  # b s n c h w
            if self.c["use_separate_rgb_encoder_per_camera"]:
                per_cam = imgs.permute(2, 0, 1, 3, 4, 5).reshape(len(self.images), b * s, *imgs.shape[3:])
                f = torch.cat([enc(x) for enc, x in zip(self.rgb_encoder, per_cam)])  # (n b s) f
                f = f.reshape(len(self.images), b, s, -1).permute(1, 2, 0, 3).reshape(b, s, -1)
            else:
                f = self.rgb_encoder(imgs.reshape(b * s * len(self.images), *imgs.shape[3:])).reshape(b, s, -1)
            feats.append(f)
        if self.env_dim:
            feats.append(batch["observation.environment_state"])
        return torch.cat(feats, dim=-1).flatten(start_dim=1)


def normalize(x, mode, st, processor):
    if mode == "MEAN_STD":
        return (x - st["mean"]) / (st["std"] + EPS)
    if mode == "MIN_MAX":
        if processor:
            denom = st["max"] - st["min"]
            denom = torch.where(denom == 0, torch.tensor(EPS), denom)
            return 2 * (x - st["min"]) / denom - 1
        x = (x - st["min"]) / (st["max"] - st["min"] + EPS)
        return x * 2 - 1
    return x


class Checkpoint:
    """A random LeRobot-style DiffusionPolicy checkpoint: config c, camera keys, statistics."""

    def __init__(self, c: dict, cameras, state_dim, env_dim, action_dim, image_shape, modes, seed=0):
        torch.manual_seed(seed)
        self.c, self.modes, self.image_shape = c, modes, image_shape
        self.images = [f"observation.images.{cam}" for cam in cameras]
        self.state_dim, self.env_dim, self.action_dim = state_dim, env_dim, action_dim
        self.diffusion = DiffusionModel(c, self.images, state_dim, env_dim, action_dim, image_shape).eval()
        with torch.no_grad():  # move GroupNorm affine off 1 / 0 so that a missed parameter shows
            for p in self.diffusion.parameters():
                p.add_(torch.randn_like(p) * 0.02)
        g = torch.Generator().manual_seed(seed + 1)
        self.stats: Dict[str, Dict[str, torch.Tensor]] = {}

        def lowdim(n):
            lo = torch.rand(n, generator=g) * -1.0 - 0.2
            return {"min": lo, "max": lo + 0.5 + torch.rand(n, generator=g), "mean": torch.randn(n, generator=g) * 0.1,
                    "std": 0.2 + torch.rand(n, generator=g)}
        self.stats["observation.state"] = lowdim(state_dim)
        self.stats["action"] = lowdim(action_dim)
        if env_dim:
            self.stats["observation.environment_state"] = lowdim(env_dim)
        for k in self.images:
            self.stats[k] = {"mean": 0.3 + 0.3 * torch.rand(3, 1, 1, generator=g),
                             "std": 0.1 + 0.2 * torch.rand(3, 1, 1, generator=g),
                             "min": torch.zeros(3, 1, 1), "max": torch.ones(3, 1, 1)}

    def features(self):
        f = {k: {"type": "VISUAL", "shape": list(self.image_shape)} for k in self.images}
        f["observation.state"] = {"type": "STATE", "shape": [self.state_dim]}
        if self.env_dim:
            f["observation.environment_state"] = {"type": "ENV", "shape": [self.env_dim]}
        return f

    def mode(self, key):
        t = "VISUAL" if key in self.images else "ENV" if key == "observation.environment_state" else \
            "ACTION" if key == "action" else "STATE"
        return self.modes.get(t, "IDENTITY")

    def save(self, out: str, layout: str, config_style: str = "features"):
        os.makedirs(out, exist_ok=True)
        cfg = dict(self.c)
        cfg["type"] = "diffusion"
        if config_style == "features":
            cfg["input_features"] = self.features()
            cfg["output_features"] = {"action": {"type": "ACTION", "shape": [self.action_dim]}}
            cfg["normalization_mapping"] = dict(self.modes)
        else:  # the older input_shapes / *_normalization_modes style
            cfg.pop("type")
            cfg["input_shapes"] = {k: v["shape"] for k, v in self.features().items()}
            cfg["output_shapes"] = {"action": [self.action_dim]}
            cfg["input_normalization_modes"] = {k: self.mode(k).lower() for k in self.features()
                                                if self.mode(k) != "IDENTITY"}
            cfg["output_normalization_modes"] = {"action": self.mode("action").lower()}
        with open(os.path.join(out, "config.json"), "w") as f:
            json.dump(cfg, f, indent=2)
        tensors = {"diffusion." + k: v for k, v in self.diffusion.state_dict().items()}
        if layout == "legacy":
            for module, keys in (("normalize_inputs", list(self.features())), ("normalize_targets", ["action"]),
                                 ("unnormalize_outputs", ["action"])):
                for key in keys:
                    mode = self.mode(key)
                    names = ("mean", "std") if mode == "MEAN_STD" else ("min", "max") if mode == "MIN_MAX" else ()
                    for n in names:
                        tensors[f"{module}.buffer_{key.replace('.', '_')}.{n}"] = self.stats[key][n].clone()
        save_file(tensors, os.path.join(out, "model.safetensors"), metadata={"format": "pt"})
        if layout == "processor":
            flat = {f"{k}.{n}": v.reshape(-1) if k in self.images else v
                    for k, st in self.stats.items() for n, v in st.items()}
            save_file(flat, os.path.join(out, "policy_preprocessor_step_3_normalizer_processor.safetensors"))
            save_file({f"action.{n}": v for n, v in self.stats["action"].items()},
                      os.path.join(out, "policy_postprocessor_step_0_unnormalizer_processor.safetensors"))
            feats = dict(self.features())
            feats["action"] = {"type": "ACTION", "shape": [self.action_dim]}
            pre = {"name": "policy_preprocessor", "steps": [
                {"registry_name": "rename_observations_processor", "config": {"rename_map": {}}},
                {"registry_name": "to_batch_processor", "config": {}},
                {"registry_name": "device_processor", "config": {"device": "cpu", "float_dtype": None}},
                {"registry_name": "normalizer_processor",
                 "config": {"eps": EPS, "features": feats, "norm_map": dict(self.modes)},
                 "state_file": "policy_preprocessor_step_3_normalizer_processor.safetensors"}]}
            post = {"name": "policy_postprocessor", "steps": [
                {"registry_name": "unnormalizer_processor",
                 "config": {"eps": EPS, "features": {"action": feats["action"]}, "norm_map": dict(self.modes)},
                 "state_file": "policy_postprocessor_step_0_unnormalizer_processor.safetensors"},
                {"registry_name": "device_processor", "config": {"device": "cpu", "float_dtype": None}}]}
            for name, d in (("policy_preprocessor.json", pre), ("policy_postprocessor.json", post)):
                with open(os.path.join(out, name), "w") as f:
                    json.dump(d, f, indent=2)

    @torch.no_grad()
    def reference(self, obs: Dict[str, torch.Tensor], cameras, x_t, t, processor: bool):
        """LeRobot's conditioning and noise prediction from omnid-style inputs: u8 (B, S, H, W, 3)
        images under `<cam>_rgb`, raw proprio, raw environment state."""
        batch = {"observation.state": normalize(obs["proprio"], self.mode("observation.state"),
                                                self.stats["observation.state"], processor)}
        for key, cam in zip(self.images, cameras):
            img = obs[f"{cam}_rgb"].permute(0, 1, 4, 2, 3).to(torch.float32) / 255.0
            batch[key] = normalize(img, self.mode(key), self.stats[key], processor)
        if self.env_dim:
            batch["observation.environment_state"] = normalize(
                obs["environment_state"], self.mode("observation.environment_state"),
                self.stats["observation.environment_state"], processor)
        cond = self.diffusion.global_cond(batch)
        return cond, self.diffusion.unet(x_t, t, cond)


def small_config(**kw) -> dict:
    c = {"n_obs_steps": 2, "horizon": 16, "n_action_steps": 8, "drop_n_last_frames": 7,
         "vision_backbone": "resnet18", "crop_shape": [40, 40], "crop_is_random": True,
         "pretrained_backbone_weights": None, "use_group_norm": True, "spatial_softmax_num_keypoints": 8,
         "use_separate_rgb_encoder_per_camera": False, "down_dims": [32, 64], "kernel_size": 5,
         "n_groups": 8, "diffusion_step_embed_dim": 16, "use_film_scale_modulation": True,
         "noise_scheduler_type": "DDPM", "num_train_timesteps": 100, "beta_schedule": "squaredcos_cap_v2",
         "beta_start": 0.0001, "beta_end": 0.02, "prediction_type": "epsilon", "clip_sample": True,
         "clip_sample_range": 1.0, "num_inference_steps": None, "do_mask_loss_for_padding": False}
    c.update(kw)
    return c


# The two cases the tests build: (name, layout, config style, config edits, cameras, env dim, modes)
CASES = [
    ("lerobot_legacy", "legacy", "shapes", {}, ["top", "wrist"], 0,
     {"VISUAL": "MEAN_STD", "STATE": "MIN_MAX", "ACTION": "MIN_MAX"}),
    ("lerobot_processor", "processor", "features",
     {"use_separate_rgb_encoder_per_camera": True, "use_film_scale_modulation": False, "noise_scheduler_type": "DDIM"},
     ["top", "wrist"], 3, {"VISUAL": "MEAN_STD", "STATE": "MEAN_STD", "ACTION": "MEAN_STD", "ENV": "MIN_MAX"}),
]


def build_case(name, layout, style, edits, cameras, env_dim, modes, root, seed=0):
    """Writes the checkpoint to root/src/<name>; returns the Checkpoint."""
    ck = Checkpoint(small_config(**edits), cameras, state_dim=4, env_dim=env_dim, action_dim=4,
                    image_shape=(3, 48, 48), modes=modes, seed=seed)
    ck.save(os.path.join(root, "src", name), layout, style)
    return ck


def reference_inputs(ck: Checkpoint, cameras, batch: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    s = ck.c["n_obs_steps"]
    _, h, w = ck.image_shape
    obs = {f"{cam}_rgb": torch.randint(0, 256, (batch, s, h, w, 3), generator=g, dtype=torch.uint8)
           for cam in cameras}
    obs["proprio"] = torch.randn(batch, s, ck.state_dim, generator=g) * 0.5
    if ck.env_dim:
        obs["environment_state"] = torch.randn(batch, s, ck.env_dim, generator=g) * 0.5
    x_t = torch.randn(batch, ck.c["horizon"], ck.action_dim, generator=g)
    t = torch.randint(0, ck.c["num_train_timesteps"], (batch,), generator=g)
    return obs, x_t, t


def main() -> None:
    """Writes a stand-in checkpoint (random weights, LeRobot's files and names) where no real one can
    be downloaded: docs/lerobot.md's walkthrough runs on it."""
    import argparse

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("out", help="the folder to write: config.json, model.safetensors, policy_*processor*")
    ap.add_argument("--layout", choices=["processor", "legacy"], default="processor")
    ap.add_argument("--cameras", default="top", help="comma-separated LeRobot camera names")
    a = ap.parse_args()
    torch.set_num_threads(2)
    ck = Checkpoint(small_config(noise_scheduler_type="DDIM", num_inference_steps=10), a.cameras.split(","),
                    state_dim=4, env_dim=0, action_dim=4, image_shape=(3, 48, 48),
                    modes={"VISUAL": "MEAN_STD", "STATE": "MIN_MAX", "ACTION": "MIN_MAX"})
    ck.save(a.out, a.layout, "features")
    print(f"wrote a stand-in LeRobot DiffusionPolicy checkpoint to {a.out}")


if __name__ == "__main__":
    main()
