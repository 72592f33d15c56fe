"""The native expert: an observation encoder and Diffusion Policy's noise-prediction U-Net.

The server calls `encode` once per request and `predict` once per denoising step, so the module is
split the same way:

    encode(obs)            obs: dict of (B, n_obs_steps, ...) tensors -> cond (B, cond_dim)
    predict(x_t, t, cond)  x_t (B, horizon, action_dim) normalized, t (B,) -> eps (same shape)

Observation inputs are what the server hands the plugin (omnid_plugin.h input kinds):
    "proprio"       float (B, T, proprio_dim), robot units (normalized inside)
    "<camera>_rgb"  uint8 (B, T, image_height, image_width, 3)
    "pointcloud"    float (B, T, num_points, 3), world frame, already cropped and subsampled
    "<extra key>"   float (B, T, length), robot units (normalized inside)
"""
from typing import Dict, Optional

import torch
from torch import nn

from .config import ExpertConfig
from .encoders import PointNetEncoder, RgbEncoder, StateMlp
from .normalize import scale_offset
from .schedule import DDPMSchedule
from .unet import ConditionalUnet1D

Obs = Dict[str, torch.Tensor]


def crop_images(images: torch.Tensor, crop_h: int, crop_w: int, random: bool,
                generator: Optional[torch.Generator] = None) -> torch.Tensor:
    """(N, H, W, C) -> (N, crop_h, crop_w, C). Centre crop starts at ((H-ch)//2, (W-cw)//2); a random
    crop draws each image's top-left corner uniformly from [0, H-ch] x [0, W-cw]."""
    n, h, w, _ = images.shape
    if not random:
        top, left = (h - crop_h) // 2, (w - crop_w) // 2
        return images[:, top:top + crop_h, left:left + crop_w]
    top = torch.randint(0, h - crop_h + 1, (n,), generator=generator)
    left = torch.randint(0, w - crop_w + 1, (n,), generator=generator)
    rows = top[:, None] + torch.arange(crop_h)[None, :]
    cols = left[:, None] + torch.arange(crop_w)[None, :]
    idx = torch.arange(n)[:, None, None]
    return images[idx, rows[:, :, None], cols[:, None, :]]


class ObsEncoder(nn.Module):
    """Per step: [rgb features of each camera in order, point-cloud features, low-dim features];
    steps concatenated oldest first into the condition vector."""

    def __init__(self, cfg: ExpertConfig):
        super().__init__()
        self.cfg = cfg
        dim = 0
        if cfg.modality == "rgb":
            r = cfg.rgb
            self.rgb = nn.ModuleDict({cam: RgbEncoder(r.backbone_widths, r.num_kp, r.feature_dim)
                                      for cam in cfg.cameras})
            dim += r.feature_dim * len(cfg.cameras)
        if cfg.modality in ("depth", "pointcloud"):
            p = cfg.pointcloud
            self.points = PointNetEncoder(p.pointnet_channels, p.feature_dim)
            dim += p.feature_dim
        low = self.lowdim_dim()
        if low:
            self.lowdim = StateMlp(low, cfg.lowdim.mlp_sizes)
            dim += self.lowdim.out_dim
        if dim == 0:
            raise ValueError("expert has no observation input")
        self.step_dim = dim
        self.cond_dim = dim * cfg.n_obs_steps
        self.set_normalization(cfg.normalization)

    def lowdim_dim(self) -> int:
        c = self.cfg
        return (c.proprio_dim if c.lowdim.use_proprio else 0) + sum(c.extra_dims[k] for k in c.lowdim.extra_keys)

    def set_normalization(self, norm: Optional[dict]):
        c = self.cfg
        self._lowdim_norm = []
        if norm is None:
            return
        if c.lowdim.use_proprio:
            self._lowdim_norm.append(("proprio",) + scale_offset(norm["proprio"]))
        for k in c.lowdim.extra_keys:
            self._lowdim_norm.append((k,) + scale_offset(norm["extra"][k]))

    def forward(self, obs: Obs, generator: Optional[torch.Generator] = None) -> torch.Tensor:
        c = self.cfg
        b, t = None, c.n_obs_steps
        feats = []
        if c.modality == "rgb":
            r = c.rgb
            for cam in c.cameras:
                img = obs[f"{cam}_rgb"]
                b = img.shape[0]
                if tuple(img.shape[1:]) != (t, r.image_height, r.image_width, 3):
                    raise ValueError(f"{cam}_rgb: expected (B, {t}, {r.image_height}, {r.image_width}, 3), "
                                     f"got {tuple(img.shape)}")
                img = img.reshape(b * t, r.image_height, r.image_width, 3)
                img = crop_images(img, r.crop_height, r.crop_width, self.training, generator)
                x = img.permute(0, 3, 1, 2).to(torch.float32) / 255.0
                feats.append(self.rgb[cam](x))
        if c.modality in ("depth", "pointcloud"):
            pts = obs["pointcloud"]
            b = pts.shape[0]
            feats.append(self.points(pts.reshape(b * t, pts.shape[2], 3).to(torch.float32)))
        if hasattr(self, "lowdim"):
            parts = []
            for key, scale, offset in self._lowdim_norm:
                x = obs[key].to(torch.float32)
                b = x.shape[0]
                parts.append(x * scale.to(x.device) + offset.to(x.device))
            x = torch.cat(parts, dim=-1)
            feats.append(self.lowdim(x.reshape(b * t, -1)))
        return torch.cat(feats, dim=-1).reshape(b, t * self.step_dim)


class DiffusionPolicy(nn.Module):
    def __init__(self, cfg: ExpertConfig):
        super().__init__()
        self.cfg = cfg
        self.obs_encoder = ObsEncoder(cfg)
        u = cfg.unet
        self.noise_pred_net = ConditionalUnet1D(
            input_dim=cfg.action_dim, global_cond_dim=self.obs_encoder.cond_dim,
            diffusion_step_embed_dim=u.diffusion_step_embed_dim, down_dims=u.down_dims,
            kernel_size=u.kernel_size, n_groups=u.n_groups, cond_predict_scale=u.cond_predict_scale)
        self.schedule = DDPMSchedule(cfg.schedule)
        self.set_normalization(cfg.normalization)

    @property
    def cond_dim(self) -> int:
        return self.obs_encoder.cond_dim

    def set_normalization(self, norm: Optional[dict]):
        self.cfg.normalization = norm
        self.obs_encoder.set_normalization(norm)
        if norm is not None:
            self._action_scale, self._action_offset = scale_offset(norm["action"])

    def normalize_action(self, a: torch.Tensor) -> torch.Tensor:
        return a * self._action_scale.to(a.device) + self._action_offset.to(a.device)

    def unnormalize_action(self, a: torch.Tensor) -> torch.Tensor:
        return (a - self._action_offset.to(a.device)) / self._action_scale.to(a.device)

    def encode(self, obs: Obs, generator: Optional[torch.Generator] = None) -> torch.Tensor:
        return self.obs_encoder(obs, generator)

    def predict(self, x_t: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        return self.noise_pred_net(x_t, t, global_cond=cond)

    def predict_epsilon(self, obs: Obs, x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        return self.predict(x_t, t, self.encode(obs))

    def loss(self, obs: Obs, actions: torch.Tensor, generator: Optional[torch.Generator] = None):
        """Epsilon-prediction MSE on a batch; actions (B, horizon, action_dim) in robot units."""
        x0 = self.normalize_action(actions)
        cond = self.encode(obs, generator)
        noise = torch.randn(x0.shape, generator=generator)
        t = torch.randint(0, self.cfg.schedule.num_train_timesteps, (x0.shape[0],), generator=generator)
        x_t = self.schedule.add_noise(x0, noise, t)
        return torch.nn.functional.mse_loss(self.predict(x_t, t, cond), noise)

    @torch.no_grad()
    def sample(self, obs: Obs, generator: Optional[torch.Generator] = None) -> torch.Tensor:
        """Reference DDPM sampler over all train timesteps -> (B, horizon, action_dim) robot units."""
        cond = self.encode(obs)
        b = cond.shape[0]
        x = torch.randn((b, self.cfg.horizon, self.cfg.action_dim), generator=generator)
        for t in reversed(range(self.cfg.schedule.num_train_timesteps)):
            eps = self.predict(x, torch.full((b,), t, dtype=torch.long), cond)
            x = self.schedule.step(eps, t, x, generator)
        return self.unnormalize_action(x)
