"""The native expert: an observation encoder and Diffusion Policy's noise-prediction U-Net.

The server calls `encode` once per request and `predict` once per denoising step, so the module is
split the same way:

    encode(obs)            obs: dict of (B, n_obs_steps, ...) tensors -> cond (B, cond_dim)
    predict(x_t, t, cond)  x_t (B, horizon, action_dim) normalized, t (B,) -> eps (same shape)

Observation inputs are what the server hands the plugin (omnid_plugin.h input kinds):
    "proprio"       float (B, T, proprio_dim), robot units (normalized inside)
    "<camera>_rgb"  uint8 (B, T, image_height, image_width, 3)
    "<camera>_mask" uint8 (B, T, image_height, image_width) labels, 0 = background (rgb.mask_labels)
    "pointcloud"    float (B, T, num_points, 3), world frame, already cropped and subsampled
    "<extra key>"   float (B, T, length), robot units (normalized inside)
    "<camera>_camera" float (B, T, 20): fx fy cx cy of the image as given, then the row-major 4x4
                    world-from-camera transform (bev)
"""
from typing import Dict, Optional

import math

import torch
from torch import nn

from .bev import BevEncoder, crop_views
from .config import ExpertConfig
from .encoders import PointNetEncoder, RgbEncoder, StateMlp
from .families import edm_scalings, karras_sigmas
from .normalize import scale_offset
from .schedule import DDPMSchedule
from .dit import DiT1D
from .unet import ConditionalUnet1D

Obs = Dict[str, torch.Tensor]


def crop_images(images: torch.Tensor, crop_h: int, crop_w: int, random: bool,
                generator: Optional[torch.Generator] = None, hires: Optional[torch.Tensor] = None,
                factor: int = 1):
    """(N, H, W, C) -> (N, crop_h, crop_w, C). Centre crop starts at ((H-ch)//2, (W-cw)//2); a random
    crop draws each image's top-left corner uniformly from [0, H-ch] x [0, W-cw]. With `hires`
    (N, factor H, factor W, C'), returns both crops, the high-resolution one of factor times the
    size at factor times the corner: the same part of the scene."""
    n, h, w, _ = images.shape
    if not random:
        top, left = (h - crop_h) // 2, (w - crop_w) // 2
        lo = images[:, top:top + crop_h, left:left + crop_w]
        if hires is None:
            return lo
        k = factor
        return lo, hires[:, k * top:k * (top + crop_h), k * left:k * (left + crop_w)]
    top = torch.randint(0, h - crop_h + 1, (n,), generator=generator)
    left = torch.randint(0, w - crop_w + 1, (n,), generator=generator)
    if hires is not None:
        return (crop_at(images, top, left, crop_h, crop_w),
                crop_at(hires, factor * top, factor * left, factor * crop_h, factor * crop_w))
    return crop_at(images, top, left, crop_h, crop_w)


def color_jitter(x: torch.Tensor, amounts, generator: Optional[torch.Generator] = None) -> torch.Tensor:
    """(N, 3, H, W) RGB in [0, 1], each image jittered on its own: brightness and contrast scaled by
    1 + U(-b, b) and 1 + U(-c, c) (contrast about the image's mean grey), saturation by 1 + U(-s, s)
    (about each pixel's grey), hue turned by U(-h, h) of a full turn (a rotation about the grey
    axis in YIQ space); clamped to [0, 1]. amounts = (b, c, s, h)."""
    b, c, s, h = (float(v) for v in amounts)
    n = x.shape[0]

    def factor(a):
        return 1.0 + (torch.rand((n, 1, 1, 1), generator=generator) * 2 - 1) * a

    grey_w = torch.tensor([0.299, 0.587, 0.114]).view(1, 3, 1, 1)
    if b > 0:
        x = x * factor(b)
    if c > 0:
        mean = (x * grey_w).sum(1, keepdim=True).mean((2, 3), keepdim=True)
        x = (x - mean) * factor(c) + mean
    if s > 0:
        grey = (x * grey_w).sum(1, keepdim=True)
        x = (x - grey) * factor(s) + grey
    if h > 0:
        theta = (torch.rand((n,), generator=generator) * 2 - 1) * h * 2 * math.pi
        to_yiq = torch.tensor([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]])
        from_yiq = torch.linalg.inv(to_yiq)
        cos, sin = torch.cos(theta), torch.sin(theta)
        rot = torch.zeros((n, 3, 3))
        rot[:, 0, 0] = 1
        rot[:, 1, 1], rot[:, 1, 2], rot[:, 2, 1], rot[:, 2, 2] = cos, -sin, sin, cos
        m = from_yiq @ rot @ to_yiq  # (N, 3, 3)
        x = torch.einsum("nij,njhw->nihw", m, x)
    return x.clamp(0.0, 1.0)


def crop_at(images: torch.Tensor, top: torch.Tensor, left: torch.Tensor, crop_h: int, crop_w: int):
    """Image i cropped from (top[i], left[i])."""
    n = images.shape[0]
    rows = top[:, None] + torch.arange(crop_h)[None, :]
    cols = left[:, None] + torch.arange(crop_w)[None, :]
    idx = torch.arange(n)[:, None, None]
    return images[idx, rows[:, :, None], cols[:, None, :]]


def backbone_out(size: int, widths) -> int:
    """The side of ResNetBackbone's output map for an input side: the stem and every block after
    the first halve it (3x3, stride 2, padding 1)."""
    for _ in range(len(widths)):
        size = (size - 1) // 2 + 1
    return size


def check_hires_sizes(r) -> None:
    """A dual-resolution expert adds the low-resolution map upsampled k times to the
    high-resolution one: their sizes must agree (e.g. crops 80 and 160 give 10 and 20)."""
    k = r.hires_factor
    for side, crop in (("height", r.crop_height), ("width", r.crop_width)):
        lo, hi = backbone_out(crop, r.backbone_widths), backbone_out(k * crop, r.hires_widths)
        if hi != k * lo:
            raise ValueError(f"rgb.hires_factor {k}: a {crop} crop {side} gives a {lo} map and its {k * crop} "
                             f"high-resolution crop a {hi} map, not {k * lo} (take a crop divisible by "
                             f"{2 ** len(r.backbone_widths)})")


class ObsEncoder(nn.Module):
    """Per step: [rgb features of each camera in order, point-cloud features, low-dim features];
    steps concatenated oldest first into the condition vector."""

    def __init__(self, cfg: ExpertConfig):
        super().__init__()
        self.cfg = cfg
        dim = 0
        if cfg.modality == "rgb":
            r = cfg.rgb
            if r.hires_factor:
                check_hires_sizes(r)
            self.rgb = nn.ModuleDict({cam: RgbEncoder(r.backbone_widths, r.num_kp, r.feature_dim,
                                                      3 + r.mask_labels, r.hires_factor, r.hires_widths)
                                      for cam in cfg.cameras})
            dim += r.feature_dim * len(cfg.cameras)
        if cfg.modality in ("depth", "pointcloud"):
            p = cfg.pointcloud
            self.points = PointNetEncoder(p.pointnet_channels, p.feature_dim)
            dim += p.feature_dim
        if cfg.modality == "bev":
            self.bev = BevEncoder(cfg.bev, len(cfg.cameras))
            dim += cfg.bev.feature_dim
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

    def hires_image(self, obs: Obs, cam: str, b: int, t: int) -> torch.Tensor:
        """<cam>_rgb_hi as (B*T, k H, k W, 3) uint8."""
        r = self.cfg.rgb
        key, k = f"{cam}_rgb_hi", r.hires_factor
        want = (b, t, k * r.image_height, k * r.image_width, 3)
        if key not in obs:
            raise ValueError(f"{key}: this expert reads each camera at {k}x resolution too")
        if tuple(obs[key].shape) != want:
            raise ValueError(f"{key}: expected {want}, got {tuple(obs[key].shape)}")
        return obs[key].reshape(b * t, k * r.image_height, k * r.image_width, 3)

    def mask_channels(self, obs: Obs, cam: str, b: int, t: int,
                      generator: Optional[torch.Generator]) -> torch.Tensor:
        """(B*T, H, W, mask_labels) uint8 one-hot of <cam>_mask; in training each label of each
        frame is blanked with probability mask_dropout (a detector's misses)."""
        r = self.cfg.rgb
        key = f"{cam}_mask"
        if key not in obs:
            raise ValueError(f"{key}: this expert reads semantic masks (rgb.mask_labels = {r.mask_labels})")
        m = obs[key]
        if tuple(m.shape) != (b, t, r.image_height, r.image_width):
            raise ValueError(f"{key}: expected ({b}, {t}, {r.image_height}, {r.image_width}), got {tuple(m.shape)}")
        m = m.reshape(b * t, r.image_height, r.image_width, 1)
        labels = torch.arange(1, r.mask_labels + 1, dtype=m.dtype)
        onehot = (m == labels).to(torch.uint8)
        if self.training and r.mask_dropout > 0:
            keep = torch.rand((b * t, 1, 1, r.mask_labels), generator=generator) >= r.mask_dropout
            onehot = onehot * keep.to(torch.uint8)
        return onehot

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
                if r.mask_labels:
                    img = torch.cat([img, self.mask_channels(obs, cam, b, t, generator)], dim=3)
                hi = None
                if r.hires_factor:
                    img, hi = crop_images(img, r.crop_height, r.crop_width, self.training, generator,
                                          hires=self.hires_image(obs, cam, b, t), factor=r.hires_factor)
                    # contiguous: torch 1.13's CPU convolution backward on this channels-last view
                    # (N, 3, 160, 160) corrupts the heap ("double free or corruption", an abort)
                    hi = hi.permute(0, 3, 1, 2).contiguous().to(torch.float32) / 255.0
                else:
                    img = crop_images(img, r.crop_height, r.crop_width, self.training, generator)
                x = img.permute(0, 3, 1, 2).to(torch.float32)
                x[:, :3] /= 255.0
                if self.training and any(v > 0 for v in r.color_jitter):
                    x = torch.cat([color_jitter(x[:, :3], r.color_jitter, generator), x[:, 3:]], dim=1)
                if self.training and r.rgb_dropout > 0:
                    keep = torch.rand((x.shape[0], 1, 1, 1), generator=generator) >= r.rgb_dropout
                    x = torch.cat([x[:, :3] * keep.to(x.dtype), x[:, 3:]], dim=1)
                feats.append(self.rgb[cam](x, hi))
        if c.modality == "bev":
            bv = c.bev
            imgs, cams = [], []
            for cam in c.cameras:
                img = obs[f"{cam}_rgb"]
                b = img.shape[0]
                if tuple(img.shape[1:]) != (t, bv.image_height, bv.image_width, 3):
                    raise ValueError(f"{cam}_rgb: expected (B, {t}, {bv.image_height}, {bv.image_width}, 3), "
                                     f"got {tuple(img.shape)}")
                imgs.append(img.reshape(b * t, bv.image_height, bv.image_width, 3))
                cams.append(obs[f"{cam}_camera"].reshape(b * t, 20))
            x, cam = crop_views(torch.stack(imgs, 1), torch.stack(cams, 1), bv.crop_height, bv.crop_width,
                                self.training, generator)
            feats.append(self.bev(x, cam))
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
        u, tr = cfg.unet, cfg.transformer
        if cfg.backbone == "unet":
            self.noise_pred_net = ConditionalUnet1D(
                input_dim=cfg.action_dim, global_cond_dim=self.obs_encoder.cond_dim,
                diffusion_step_embed_dim=u.diffusion_step_embed_dim, down_dims=u.down_dims,
                kernel_size=u.kernel_size, n_groups=u.n_groups, cond_predict_scale=u.cond_predict_scale)
        elif cfg.backbone == "transformer":
            self.noise_pred_net = DiT1D(
                input_dim=cfg.action_dim, global_cond_dim=self.obs_encoder.cond_dim, horizon=cfg.horizon,
                n_emb=tr.n_emb, n_layer=tr.n_layer, n_head=tr.n_head, mlp_ratio=tr.mlp_ratio,
                p_drop_attn=tr.p_drop_attn)
        else:
            raise ValueError(f"backbone: expected unet or transformer, got {cfg.backbone!r}")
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

    @property
    def family(self) -> str:
        return self.cfg.family.family

    def predict(self, x_t: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """ddpm: the model output at integer train timesteps t (epsilon)."""
        return self.noise_pred_net(x_t, t, global_cond=cond)

    def predict_level(self, x: torch.Tensor, level: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """edm / consistency: D(x, sigma) (level = sigma, x = x0 + sigma n); flow: the velocity
        at time level (x = (1 - t) x0 + t n). What the plugin's predict_level returns."""
        f = self.cfg.family
        level = level.to(torch.float32).reshape(-1)
        if f.family in ("edm", "consistency"):
            c_skip, c_out, c_in, c_noise = edm_scalings(level, f)
            shape = (-1, 1, 1)
            out = self.noise_pred_net(x * c_in.reshape(shape), c_noise, global_cond=cond)
            return c_skip.reshape(shape) * x + c_out.reshape(shape) * out
        if f.family == "flow":
            return self.noise_pred_net(x, f.time_scale * level, global_cond=cond)
        raise ValueError(f"predict_level: family {f.family!r} uses predict(x_t, t, cond)")

    def predict_epsilon(self, obs: Obs, x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        return self.predict(x_t, t, self.encode(obs))

    def loss(self, obs: Obs, actions: torch.Tensor, generator: Optional[torch.Generator] = None,
             cond: Optional[torch.Tensor] = None):
        """The family's training loss on a batch; actions (B, horizon, action_dim) in robot units.
        ddpm: epsilon MSE. edm: EDM's weighted denoising loss, written in F space (the weight
        lambda(sigma) = 1 / c_out^2 makes it plain MSE against (x0 - c_skip x) / c_out).
        flow: velocity MSE with t ~ U(0, 1). `cond` skips encoding (a frozen encoder)."""
        x0 = self.normalize_action(actions)
        if cond is None:
            cond = self.encode(obs, generator)
        noise = torch.randn(x0.shape, generator=generator)
        b = x0.shape[0]
        f = self.cfg.family
        if f.family == "ddpm":
            t = torch.randint(0, self.cfg.schedule.num_train_timesteps, (b,), generator=generator)
            x_t = self.schedule.add_noise(x0, noise, t)
            return torch.nn.functional.mse_loss(self.predict(x_t, t, cond), noise)
        if f.family == "edm":
            sigma = torch.exp(f.p_mean + f.p_std * torch.randn((b,), generator=generator))
            c_skip, c_out, c_in, c_noise = edm_scalings(sigma, f)
            shape = (-1, 1, 1)
            x = x0 + sigma.reshape(shape) * noise
            target = (x0 - c_skip.reshape(shape) * x) / c_out.reshape(shape)
            out = self.noise_pred_net(x * c_in.reshape(shape), c_noise, global_cond=cond)
            return torch.nn.functional.mse_loss(out, target)
        if f.family == "flow":
            t = torch.rand((b,), generator=generator)
            x_t = (1 - t).reshape(-1, 1, 1) * x0 + t.reshape(-1, 1, 1) * noise
            return torch.nn.functional.mse_loss(self.predict_level(x_t, t, cond), noise - x0)
        raise ValueError(f"family {f.family!r} is trained by omnid_train.distill")

    @torch.no_grad()
    def sample(self, obs: Obs, generator: Optional[torch.Generator] = None, steps: Optional[int] = None,
               sigmas: Optional[list] = None) -> torch.Tensor:
        """Reference sampler of the family -> (B, horizon, action_dim) robot units. ddpm: DDPM over
        all train timesteps. edm: Heun on `steps` (default 18) Karras levels. consistency: the
        multistep chain `sigmas` (default sigma_max alone). flow: Euler with `steps` (default 10)."""
        cond = self.encode(obs)
        b = cond.shape[0]
        shape = (b, self.cfg.horizon, self.cfg.action_dim)
        f = self.cfg.family
        if f.family == "ddpm":
            x = torch.randn(shape, generator=generator)
            for t in reversed(range(self.cfg.schedule.num_train_timesteps)):
                eps = self.predict(x, torch.full((b,), t, dtype=torch.long), cond)
                x = self.schedule.step(eps, t, x, generator)
            return self.unnormalize_action(x)
        if f.family == "edm":
            return self.unnormalize_action(edm_heun(self, cond, shape, steps or 18, generator))
        if f.family == "consistency":
            return self.unnormalize_action(consistency_chain(self, cond, shape, sigmas or [f.sigma_max], generator))
        x = torch.randn(shape, generator=generator)
        n = steps or 10
        for i in range(n):
            t, t_next = 1 - i / n, 1 - (i + 1) / n
            x = x + (t_next - t) * self.predict_level(x, torch.full((b,), t), cond)
        return self.unnormalize_action(x)


def edm_heun(model, cond, shape, steps: int, generator=None, clip: Optional[float] = None) -> torch.Tensor:
    """Karras et al.'s Algorithm 1 (deterministic Heun, Euler on the last step to sigma 0)."""
    f = model.cfg.family
    sig = karras_sigmas(steps, f.sigma_min, f.sigma_max, f.rho).tolist() + [0.0]
    b = shape[0]
    x = torch.randn(shape, generator=generator, dtype=torch.float32) * sig[0]

    def denoise(x, s):
        d = model.predict_level(x, torch.full((b,), s), cond)
        return d.clamp(-clip, clip) if clip else d

    for i in range(steps):
        s, s_next = sig[i], sig[i + 1]
        d = (x - denoise(x, s)) / s
        x_next = x + (s_next - s) * d
        if s_next > 0:
            d2 = (x_next - denoise(x_next, s_next)) / s_next
            x_next = x + (s_next - s) * 0.5 * (d + d2)
        x = x_next
    return x


def consistency_chain(model, cond, shape, sigmas, generator=None) -> torch.Tensor:
    """Multistep consistency sampling: x = sigma_0 z, x0 = f(x, sigma_0); for each later sigma,
    x = x0 + sqrt(sigma^2 - sigma_min^2) z, x0 = f(x, sigma)."""
    f = model.cfg.family
    b = shape[0]
    x = torch.randn(shape, generator=generator) * sigmas[0]
    x0 = model.predict_level(x, torch.full((b,), sigmas[0]), cond)
    for s in sigmas[1:]:
        z = torch.randn(shape, generator=generator)
        x = x0 + (s * s - f.sigma_min ** 2) ** 0.5 * z
        x0 = model.predict_level(x, torch.full((b,), s), cond)
    return x0
