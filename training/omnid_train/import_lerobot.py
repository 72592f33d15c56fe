"""Imports a LeRobot DiffusionPolicy checkpoint as an omnid `torchscript` expert folder.

    python3 -m omnid_train.import_lerobot CHECKPOINT_DIR OUT_DIR [--camera LEROBOT=OMNID ...]
        [--proprio-keys eef_pos,gripper] [--device cpu] [--threads N] [--native-convolutions]

CHECKPOINT_DIR is what LeRobot's save_pretrained writes: config.json and model.safetensors, with
the normalization statistics either inside model.safetensors (buffers normalize_inputs.* /
normalize_targets.* / unnormalize_outputs.*, older LeRobot) or in policy_preprocessor*.json /
policy_postprocessor*.json and their state files (LeRobot >= 0.4). Both config.json styles are
read: input_features / output_features / normalization_mapping, and the older input_shapes /
output_shapes / input_normalization_modes / output_normalization_modes.

The expert runs LeRobot's network at eval: the RGB encoder (a torchvision ResNet cut before its
pooling, BatchNorm or GroupNorm, SpatialSoftmax keypoints, Linear + ReLU, centre crop), the
observation conditioning (state, then each camera's features, then the environment state, per
step) and the 1-D conditional U-Net, which is Diffusion Policy's and so omnid_train's
ConditionalUnet1D under other parameter names. dp_native has no ResNet backbone, so the importer
writes a TorchScript module (the `torchscript` plugin serves it). Input normalization is inside
the module; the action statistics go to expert.yaml as min / max, which the server un-normalizes
with (MEAN_STD is min = mean - std, max = mean + std; exact).

Observation keys map to omnid inputs: `observation.images.<cam>` (or `observation.image`) to the
camera given by --camera (default: the LeRobot name), `observation.state` to the request's
proprio, `observation.environment_state` to the request's extra tensor `environment_state`. The
mapping is written into expert.yaml (observation_mapping). A field the importer cannot honour is
refused with a message naming it.
"""
import argparse
import glob
import json
import math
import os
import sys
from typing import Dict, List, Optional

import torch
import torch.nn.functional as F
from torch import nn

from .export_torchscript import gemm_convolutions, torchscript_yaml, trace, write_folder
from .safetensors_format import load_file_with_metadata
from .unet import ConditionalUnet1D

BACKBONES = {"resnet18": 512, "resnet34": 512, "resnet50": 2048}
MODES = ("MIN_MAX", "MEAN_STD", "IDENTITY")
DEFAULT_MAPPING = {"VISUAL": "MEAN_STD", "STATE": "MIN_MAX", "ACTION": "MIN_MAX"}
STATE, ENV = "observation.state", "observation.environment_state"
# Fields the importer must see at these values (or absent) to reproduce LeRobot's eval forward.
NEUTRAL = {"resize_shape": None, "crop_ratio": 1.0, "compile_model": False}


class ImportError_(ValueError):
    """A checkpoint field the importer cannot honour; the message names it."""


def refuse(field: str, why: str):
    raise ImportError_(f"{field}: {why}")


# ---- config.json -------------------------------------------------------------------------------

class Features:
    """What config.json says about the observations and the action."""

    def __init__(self, cfg: dict):
        if cfg.get("type", "diffusion") != "diffusion":
            refuse("type", f"{cfg.get('type')!r} is not a diffusion policy")
        self.features: Dict[str, dict] = {}
        self.modes: Dict[str, str] = {}
        if "input_features" in cfg:
            mapping = dict(DEFAULT_MAPPING)
            mapping.update(cfg.get("normalization_mapping") or {})
            for group in ("input_features", "output_features"):
                for key, ft in (cfg.get(group) or {}).items():
                    self.features[key] = {"type": ft["type"], "shape": list(ft["shape"])}
                    self.modes[key] = mapping.get(ft["type"], "IDENTITY")
        elif "input_shapes" in cfg:
            modes = dict(cfg.get("input_normalization_modes") or {})
            modes.update(cfg.get("output_normalization_modes") or {})
            for group in ("input_shapes", "output_shapes"):
                for key, shape in (cfg.get(group) or {}).items():
                    self.features[key] = {"type": feature_type(key), "shape": list(shape)}
                    self.modes[key] = str(modes.get(key, "identity")).upper()
        else:
            refuse("input_features", "config.json has neither input_features nor input_shapes")
        for key, ft in self.features.items():
            if ft["type"] not in ("VISUAL", "STATE", "ENV", "ACTION"):
                refuse(f"input_features.{key}", f"type {ft['type']} has no omnid input")
            if self.modes[key] not in MODES:
                refuse(f"normalization_mapping.{ft['type']}", f"{self.modes[key]} for {key} is not one of "
                       f"{', '.join(MODES)}")
        self.images = [k for k, ft in self.features.items() if ft["type"] == "VISUAL"]
        if STATE not in self.features:
            refuse("input_features.observation.state", "a diffusion policy needs observation.state")
        if "action" not in self.features:
            refuse("output_features.action", "missing")
        self.env = ENV if ENV in self.features else None
        shapes = {tuple(self.features[k]["shape"]) for k in self.images}
        if len(shapes) > 1:
            refuse("input_features", f"cameras have different image shapes {sorted(shapes)}")
        for k in self.images:
            if len(self.features[k]["shape"]) != 3 or self.features[k]["shape"][0] != 3:
                refuse(f"input_features.{k}.shape", f"{self.features[k]['shape']} is not [3, H, W]")

    def dim(self, key: str) -> int:
        return int(math.prod(self.features[key]["shape"]))


def feature_type(key: str) -> str:
    if key.startswith("observation.image"):
        return "VISUAL"
    if key == STATE:
        return "STATE"
    if key == ENV:
        return "ENV"
    if key == "action":
        return "ACTION"
    refuse(f"input_shapes.{key}", "no omnid input of this kind")


def check_config(cfg: dict, feats: Features) -> None:
    backbone = cfg.get("vision_backbone", "resnet18")
    if feats.images and backbone not in BACKBONES:
        refuse("vision_backbone", f"{backbone!r} is not one of {', '.join(BACKBONES)}")
    if feats.images and cfg.get("use_group_norm", True) and cfg.get("pretrained_backbone_weights"):
        refuse("use_group_norm", "true with pretrained_backbone_weights set (LeRobot refuses it too)")
    if str(cfg.get("noise_scheduler_type", "DDPM")).upper() not in ("DDPM", "DDIM"):
        refuse("noise_scheduler_type", f"{cfg.get('noise_scheduler_type')!r} is not DDPM or DDIM")
    if cfg.get("prediction_type", "epsilon") not in ("epsilon", "sample"):
        refuse("prediction_type", f"{cfg.get('prediction_type')!r} is not epsilon or sample")
    if cfg.get("beta_schedule", "squaredcos_cap_v2") not in ("linear", "scaled_linear", "squaredcos_cap_v2"):
        refuse("beta_schedule", f"{cfg.get('beta_schedule')!r} is not linear, scaled_linear or squaredcos_cap_v2")
    for key, neutral in NEUTRAL.items():
        if cfg.get(key, neutral) != neutral:
            refuse(key, f"{cfg[key]!r}: only {neutral!r} is supported")
    crop = cfg.get("crop_shape")
    if feats.images and crop is not None:
        _, h, w = feats.features[feats.images[0]]["shape"]
        if len(crop) != 2 or crop[0] > h or crop[1] > w:
            refuse("crop_shape", f"{crop} does not fit the images ({h} x {w})")


# ---- normalization statistics --------------------------------------------------------------------

def affine(mode: str, st: Dict[str, torch.Tensor], eps: float, processor: bool, field: str):
    """(scale, offset) with normalize(x) = x * scale + offset, as LeRobot computes it."""
    def get(name):
        if name not in st:
            refuse(field, f"no {name} statistic")
        t = st[name].to(torch.float64)
        if not torch.isfinite(t).all():
            refuse(field, f"{name} is not finite (the checkpoint was saved without dataset statistics)")
        return t

    if mode == "IDENTITY":
        return None
    if mode == "MEAN_STD":
        inv = 1.0 / (get("std") + eps)
        return inv, -get("mean") * inv
    lo, hi = get("min"), get("max")
    denom = torch.where(hi - lo == 0, torch.full_like(lo, eps), hi - lo) if processor else hi - lo + eps
    return 2.0 / denom, -2.0 * lo / denom - 1.0


def action_min_max(mode: str, st: Dict[str, torch.Tensor], field: str) -> dict:
    """The server's un-normalization x = (x_norm + 1) / 2 (max - min) + min for LeRobot's."""
    if mode == "MEAN_STD":
        for name in ("mean", "std"):
            if name not in st:
                refuse(field, f"no {name} statistic")
        lo, hi = st["mean"] - st["std"], st["mean"] + st["std"]
    else:
        for name in ("min", "max"):
            if name not in st:
                refuse(field, f"no {name} statistic")
        lo, hi = st["min"], st["max"]
    for name, t in (("min", lo), ("max", hi)):
        if not torch.isfinite(t).all():
            refuse(field, f"{name} is not finite (the checkpoint was saved without dataset statistics)")
    return {"min": [float(v) for v in lo.reshape(-1)], "max": [float(v) for v in hi.reshape(-1)]}


def legacy_stats(tensors: Dict[str, torch.Tensor], key: str, module: str) -> Dict[str, torch.Tensor]:
    prefix = f"{module}.buffer_{key.replace('.', '_')}."
    return {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}


def processor_stats(ckpt: str, kind: str, registry: str):
    """(stats by feature, eps) of the `registry` step of policy_<kind>processor*.json, or None."""
    files = sorted(glob.glob(os.path.join(ckpt, f"policy_{kind}processor*.json")))
    for path in files:
        with open(path) as f:
            pipe = json.load(f)
        for step in pipe.get("steps", []):
            if step.get("registry_name") != registry:
                continue
            st = {}
            if step.get("state_file"):
                flat, _ = load_file_with_metadata(os.path.join(ckpt, step["state_file"]))
                for k, v in flat.items():
                    feat, stat = k.rsplit(".", 1)
                    st.setdefault(feat, {})[stat] = v
            return st, float((step.get("config") or {}).get("eps", 1e-8)), path
    return None


# ---- the network -------------------------------------------------------------------------------

def resnet_backbone(name: str, group_norm: bool) -> nn.Sequential:
    import torchvision

    model = getattr(torchvision.models, name)(weights=None)
    backbone = nn.Sequential(*list(model.children())[:-2])
    if group_norm:
        def swap(module):
            for child_name, child in module.named_children():
                if isinstance(child, nn.BatchNorm2d):
                    setattr(module, child_name, nn.GroupNorm(child.num_features // 16, child.num_features))
                else:
                    swap(child)
        swap(backbone)
    return backbone


class KeypointPool(nn.Module):
    """LeRobot's SpatialSoftmax: `nets` 1x1 conv, softmax over pixels, expected (x, y) from the
    `pos_grid` buffer the checkpoint holds."""

    def __init__(self, channels: int, h: int, w: int, num_kp: int):
        super().__init__()
        self.nets = nn.Conv2d(channels, num_kp, 1)
        self.register_buffer("pos_grid", torch.zeros(h * w, 2))
        self.hw, self.num_kp = h * w, num_kp

    def forward(self, x):
        att = F.softmax(self.nets(x).reshape(-1, self.hw), dim=-1)
        return (att @ self.pos_grid).reshape(x.shape[0], self.num_kp * 2)


class RgbEncoder(nn.Module):
    def __init__(self, cfg: dict, image_hw):
        super().__init__()
        crop = cfg.get("crop_shape")
        self.crop = tuple(crop) if crop is not None else None
        self.backbone = resnet_backbone(cfg.get("vision_backbone", "resnet18"), cfg.get("use_group_norm", True))
        h, w = self.crop or image_hw
        if self.crop is not None:  # torchvision's CenterCrop offsets, fixed by the image size
            self.top = int(round((image_hw[0] - h) / 2.0))
            self.left = int(round((image_hw[1] - w) / 2.0))
        with torch.no_grad():
            fh, fw = self.backbone(torch.zeros(1, 3, h, w)).shape[-2:]
        kp = int(cfg.get("spatial_softmax_num_keypoints", 32))
        self.pool = KeypointPool(BACKBONES[cfg.get("vision_backbone", "resnet18")], fh, fw, kp)
        self.out = nn.Linear(2 * kp, 2 * kp)
        self.feature_dim = 2 * kp

    def forward(self, x):  # (N, 3, H, W) float, normalized
        if self.crop is not None:
            x = x[..., self.top:self.top + self.crop[0], self.left:self.left + self.crop[1]]
        return F.relu(self.out(self.pool(self.backbone(x))))


class LeRobotDiffusion(nn.Module):
    """encode(obs) / predict(x, t, cond) of a LeRobot DiffusionPolicy at eval (ddpm family)."""

    def __init__(self, cfg: dict, feats: Features, cameras: List[str]):
        super().__init__()
        self.cameras = cameras
        self.n_obs_steps = int(cfg.get("n_obs_steps", 2))
        per_step = feats.dim(STATE) + (feats.dim(ENV) if feats.env else 0)
        self.separate = bool(cfg.get("use_separate_rgb_encoder_per_camera", False))
        if feats.images:
            hw = feats.features[feats.images[0]]["shape"][1:]
            if self.separate:
                self.rgb_encoder = nn.ModuleList([RgbEncoder(cfg, hw) for _ in feats.images])
                per_step += self.rgb_encoder[0].feature_dim * len(feats.images)
            else:
                self.rgb_encoder = RgbEncoder(cfg, hw)
                per_step += self.rgb_encoder.feature_dim * len(feats.images)
        self.has_env = feats.env is not None
        self.cond_dim = per_step * self.n_obs_steps
        self.frame_dim = per_step
        self.unet = ConditionalUnet1D(
            input_dim=feats.dim("action"), global_cond_dim=self.cond_dim,
            diffusion_step_embed_dim=int(cfg.get("diffusion_step_embed_dim", 128)),
            down_dims=list(cfg.get("down_dims", [512, 1024, 2048])), kernel_size=int(cfg.get("kernel_size", 5)),
            n_groups=int(cfg.get("n_groups", 8)), cond_predict_scale=bool(cfg.get("use_film_scale_modulation", True)))
        n = max(1, len(cameras))
        for name, size in (("state", feats.dim(STATE)), ("env", feats.dim(ENV) if feats.env else 1)):
            self.register_buffer(f"{name}_scale", torch.ones(size))
            self.register_buffer(f"{name}_offset", torch.zeros(size))
        self.register_buffer("image_scale", torch.ones(n, 3, 1, 1))
        self.register_buffer("image_offset", torch.zeros(n, 3, 1, 1))

    def encode(self, obs: Dict[str, torch.Tensor]) -> torch.Tensor:
        state = obs["proprio"]
        b, s = state.shape[0], state.shape[1]
        feats = [state * self.state_scale + self.state_offset]
        if self.cameras:
            per_cam = []
            for i, cam in enumerate(self.cameras):
                img = obs[f"{cam}_rgb"].reshape(b * s, *obs[f"{cam}_rgb"].shape[2:])
                x = img.permute(0, 3, 1, 2).to(torch.float32) / 255.0
                x = x * self.image_scale[i] + self.image_offset[i]
                if self.separate:
                    per_cam.append(self.rgb_encoder[i](x).reshape(b, s, -1))
                else:
                    per_cam.append(x)
            if self.separate:
                feats.append(torch.cat(per_cam, dim=-1))
            else:  # LeRobot's "(b s n) c h w": one encoder pass over every camera of every step
                x = torch.stack(per_cam, dim=1).reshape(b * s * len(self.cameras), *per_cam[0].shape[1:])
                feats.append(self.rgb_encoder(x).reshape(b, s, -1))
        if self.has_env:
            feats.append(obs["environment_state"] * self.env_scale + self.env_offset)
        return torch.cat(feats, dim=-1).reshape(b, -1)

    def predict(self, x, t, cond):
        return self.unet(x, t, cond)

    # LeRobot's conditioning is per frame (each step's state, camera features and environment
    # state, concatenated step-major), so the server can encode each frame once.
    def encode_frame(self, obs: Dict[str, torch.Tensor]) -> torch.Tensor:
        return self.encode(obs)

    def combine_frames(self, frames: torch.Tensor) -> torch.Tensor:
        return frames.reshape(frames.shape[0], -1)


def unet_key(k: str) -> str:
    """LeRobot's U-Net parameter names -> Diffusion Policy's (omnid_train.unet)."""
    k = k.replace(".conv1.", ".blocks.0.").replace(".conv2.", ".blocks.1.")
    parts = k.split(".")
    # down_modules.i.2.weight / up_modules.i.2.weight: a bare Conv1d there, Down/Upsample1d.conv here
    if len(parts) == 4 and parts[0] in ("down_modules", "up_modules") and parts[2] == "2":
        k = ".".join(parts[:3] + ["conv", parts[3]])
    return k


def load_weights(model: LeRobotDiffusion, tensors: Dict[str, torch.Tensor]) -> None:
    tensors = {k.replace("_orig_mod.", ""): v for k, v in tensors.items()}
    unet, enc, unknown = {}, {}, []
    for k, v in tensors.items():
        if k.startswith("diffusion.unet."):
            unet[unet_key(k[len("diffusion.unet."):])] = v
        elif k.startswith("diffusion.rgb_encoder."):
            enc[k[len("diffusion.rgb_encoder."):]] = v
        elif not k.startswith(("normalize_inputs.", "normalize_targets.", "unnormalize_outputs.")):
            unknown.append(k)
    if unknown:
        refuse("model.safetensors", f"tensors the importer cannot map: {', '.join(sorted(unknown)[:5])}")

    def load(module, sd, what):
        own = module.state_dict()
        missing = sorted(set(own) - set(sd))
        extra = sorted(set(sd) - set(own))
        if missing or extra:
            refuse(f"model.safetensors ({what})", f"missing {missing[:4]}, unexpected {extra[:4]}")
        for k, v in sd.items():
            if tuple(v.shape) != tuple(own[k].shape):
                refuse(f"model.safetensors ({what}.{k})", f"shape {tuple(v.shape)}, the config needs "
                       f"{tuple(own[k].shape)}")
        module.load_state_dict({k: v.to(torch.float32) for k, v in sd.items()}, strict=True)

    load(model.unet, unet, "diffusion.unet")
    if model.cameras:
        load(model.rgb_encoder, enc, "diffusion.rgb_encoder")
    elif enc:
        refuse("model.safetensors", "diffusion.rgb_encoder.* tensors but no VISUAL input feature")


# ---- the import --------------------------------------------------------------------------------

def import_checkpoint(ckpt: str, out_dir: str, camera_map: Optional[Dict[str, str]] = None,
                      proprio_keys: Optional[List[str]] = None, device: str = "cpu", threads: int = 0,
                      gemm_convs: bool = True) -> dict:
    with open(os.path.join(ckpt, "config.json")) as f:
        cfg = json.load(f)
    feats = Features(cfg)
    check_config(cfg, feats)
    camera_map = dict(camera_map or {})
    for k in camera_map:
        if k not in feats.images:
            refuse(f"--camera {k}", f"not a VISUAL input of the checkpoint ({', '.join(feats.images) or 'none'})")
    cameras = []
    for k in feats.images:
        default = k.split(".", 2)[2] if k.startswith("observation.images.") else "image"
        cameras.append(camera_map.get(k, default))
    if len(set(cameras)) != len(cameras):
        refuse("--camera", f"two LeRobot cameras map to one omnid camera: {cameras}")

    tensors, _ = load_file_with_metadata(os.path.join(ckpt, "model.safetensors"))
    pre = processor_stats(ckpt, "pre", "normalizer_processor")
    post = processor_stats(ckpt, "post", "unnormalizer_processor")
    if pre is not None:
        layout, eps = "processor", pre[1]
        stats_in = pre[0]
        stats_out = post[0] if post is not None else pre[0]
        norm_of = lambda key, out=False: (stats_out if out else stats_in).get(key, {})  # noqa: E731
    else:
        layout, eps = "legacy", 1e-8
        norm_of = lambda key, out=False: legacy_stats(  # noqa: E731
            tensors, key, "unnormalize_outputs" if out else "normalize_inputs")

    model = LeRobotDiffusion(cfg, feats, cameras)
    load_weights(model, tensors)
    processor = layout == "processor"
    with torch.no_grad():
        for key, name in ((STATE, "state"), (ENV, "env")):
            if key == ENV and not feats.env:
                continue
            a = affine(feats.modes[key], norm_of(key), eps, processor, f"{layout} statistics of {key}")
            if a is not None:
                getattr(model, f"{name}_scale").copy_(a[0].reshape(-1))
                getattr(model, f"{name}_offset").copy_(a[1].reshape(-1))
        for i, key in enumerate(feats.images):
            a = affine(feats.modes[key], norm_of(key), eps, processor, f"{layout} statistics of {key}")
            if a is not None:
                model.image_scale[i].copy_(a[0].reshape(3, 1, 1))
                model.image_offset[i].copy_(a[1].reshape(3, 1, 1))
    amode = feats.modes["action"]
    if amode == "IDENTITY":
        n = feats.dim("action")
        action = {"min": [-1.0] * n, "max": [1.0] * n}
    else:
        action = action_min_max(amode, norm_of("action", out=True), f"{layout} statistics of action")
    model.eval()
    # The U-Net's 1-D convolutions as matrix products (export_torchscript.GemmConv1d): libtorch's
    # own make a batch of two cost 3.5x one row at LeRobot's default widths.
    convs = gemm_convolutions(model.unet) if gemm_convs else 0

    n_obs = model.n_obs_steps
    _, h, w = feats.features[feats.images[0]]["shape"] if feats.images else (3, 0, 0)
    inputs = [{"kind": "rgb", "name": f"{cam}_rgb", "camera": cam, "height": h, "width": w} for cam in cameras]
    inputs.append({"kind": "proprio", "name": "proprio", "length": feats.dim(STATE)})
    if feats.env:
        inputs.append({"kind": "extra", "name": "environment_state", "length": feats.dim(ENV)})

    def make_obs(b):
        g = torch.Generator().manual_seed(b)
        obs = {f"{cam}_rgb": torch.randint(0, 256, (b, n_obs, h, w, 3), generator=g, dtype=torch.uint8)
               for cam in cameras}
        obs["proprio"] = torch.randn(b, n_obs, feats.dim(STATE), generator=g)
        if feats.env:
            obs["environment_state"] = torch.randn(b, n_obs, feats.dim(ENV), generator=g)
        return obs

    horizon = int(cfg.get("horizon", 16))
    traced = trace(model, make_obs, model.cond_dim, horizon, feats.dim("action"), "ddpm",
                   int(cfg.get("num_train_timesteps", 100)))
    mapping = {k: {"camera": cam} for k, cam in zip(feats.images, cameras)}
    mapping[STATE] = {"proprio": list(proprio_keys or [])}
    if feats.env:
        mapping[ENV] = {"extra": "environment_state"}
    d = {"modality": "rgb" if cameras else "state", "cameras": cameras, "proprio_keys": list(proprio_keys or []),
         "inputs": inputs, "cond_dim": model.cond_dim, "frame_dim": model.frame_dim,
         "action_dim": feats.dim("action"), "horizon": horizon,
         "n_obs_steps": n_obs, "n_action_steps": int(cfg.get("n_action_steps", 8)),
         "schedule": {"num_train_timesteps": int(cfg.get("num_train_timesteps", 100)),
                      "beta_schedule": cfg.get("beta_schedule", "squaredcos_cap_v2"),
                      "beta_start": float(cfg.get("beta_start", 1e-4)), "beta_end": float(cfg.get("beta_end", 0.02)),
                      "prediction_type": cfg.get("prediction_type", "epsilon"),
                      "clip_sample": bool(cfg.get("clip_sample", True)),
                      "clip_sample_range": float(cfg.get("clip_sample_range", 1.0))},
         "family": "ddpm", "normalization": {"action": action}}
    meta = torchscript_yaml(d, device, threads, {
        "imported_from": "lerobot DiffusionPolicy", "checkpoint": os.path.basename(os.path.normpath(ckpt)),
        "statistics": layout, "num_inference_steps": cfg.get("num_inference_steps"),
        "noise_scheduler_type": cfg.get("noise_scheduler_type", "DDPM"), "by": "omnid_train.import_lerobot",
        "unet_convolutions": f"{convs} as matrix products" if convs else "libtorch's"})
    meta["observation_mapping"] = mapping
    write_folder(traced, meta, out_dir,
                 "# omnid torchscript expert (docs/torchscript.md), imported from a LeRobot DiffusionPolicy.\n")
    return meta


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("checkpoint_dir")
    ap.add_argument("out_dir")
    ap.add_argument("--camera", action="append", default=[], metavar="LEROBOT=OMNID",
                    help="map observation.images.<cam> (give the whole key or <cam>) to an omnid camera")
    ap.add_argument("--proprio-keys", default="", help="the omnid proprio fields observation.state holds, in order")
    ap.add_argument("--device", default="cpu", help="cpu or cuda:N (written into expert.yaml)")
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--native-convolutions", action="store_true",
                    help="keep libtorch's 1-D convolutions in the U-Net (default: matrix products, which batch)")
    a = ap.parse_args(argv)
    cams = {}
    for item in a.camera:
        if "=" not in item:
            print(f"import_lerobot: --camera {item!r} is not LEROBOT=OMNID", file=sys.stderr)
            return 2
        k, v = item.split("=", 1)
        cams[k if k.startswith("observation.") else f"observation.images.{k}"] = v
    torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))
    try:
        meta = import_checkpoint(a.checkpoint_dir, a.out_dir, cams,
                                 [k for k in a.proprio_keys.split(",") if k], a.device, a.threads,
                                 gemm_convs=not a.native_convolutions)
    except (ImportError_, OSError, KeyError, json.JSONDecodeError) as e:
        print(f"import_lerobot: {e}", file=sys.stderr)
        return 1
    print(f"{a.out_dir}: cameras {meta['cameras']}, cond_dim {meta['cond_dim']}, statistics from the "
          f"{meta['source']['statistics']} layout")
    return 0


if __name__ == "__main__":
    sys.exit(main())
