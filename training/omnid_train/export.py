"""An expert folder: expert.yaml + weights.safetensors, written by training, read by dp_native.

`load_expert(dir)` rebuilds the PyTorch module from the folder alone; the C++ plugin's parity tests
compare against it.
"""
import os
from typing import Optional

import torch
import yaml

from .config import ExpertConfig
from .policy import DiffusionPolicy
from .safetensors_format import load_file_with_metadata, save_file

FORMAT = "omnid-dp-native/1"
WEIGHTS = "weights.safetensors"
UNET_PREFIX = "noise_pred_net."
ENCODER_PREFIX = "obs_encoder."


def input_specs(cfg: ExpertConfig) -> list:
    """The inputs the plugin declares, in declaration order (omnid_input_spec)."""
    specs = []
    if cfg.modality == "rgb":
        for cam in cfg.cameras:
            specs.append({"kind": "rgb", "name": f"{cam}_rgb", "camera": cam,
                          "height": cfg.rgb.image_height, "width": cfg.rgb.image_width})
            if cfg.rgb.hires_factor:
                k = cfg.rgb.hires_factor
                specs.append({"kind": "rgb", "name": f"{cam}_rgb_hi", "camera": cam,
                              "height": k * cfg.rgb.image_height, "width": k * cfg.rgb.image_width})
            if cfg.rgb.mask_labels:
                specs.append({"kind": "mask", "name": f"{cam}_mask", "camera": cam,
                              "height": cfg.rgb.image_height, "width": cfg.rgb.image_width})
    if cfg.modality == "bev":
        for cam in cfg.cameras:
            specs.append({"kind": "rgb", "name": f"{cam}_rgb", "camera": cam,
                          "height": cfg.bev.image_height, "width": cfg.bev.image_width})
            specs.append({"kind": "camera", "name": f"{cam}_camera", "camera": cam,
                          "height": cfg.bev.image_height, "width": cfg.bev.image_width})
    if cfg.modality in ("depth", "pointcloud"):
        p = cfg.pointcloud
        specs.append({"kind": "pointcloud", "name": "pointcloud", "camera": ",".join(cfg.cameras),
                      "num_points": p.num_points, "bounds_min": list(p.bounds_min),
                      "bounds_max": list(p.bounds_max)})
    if cfg.lowdim.use_proprio:
        specs.append({"kind": "proprio", "name": "proprio", "length": cfg.proprio_dim})
    for k in cfg.lowdim.extra_keys:
        specs.append({"kind": "extra", "name": k, "length": cfg.extra_dims[k]})
    return specs


def expert_dict(model: DiffusionPolicy, training: Optional[dict] = None) -> dict:
    cfg = model.cfg
    d = cfg.to_dict()
    if cfg.modality != "rgb":
        d.pop("rgb")
    if cfg.modality not in ("depth", "pointcloud"):
        d.pop("pointcloud")
    if cfg.modality != "bev":
        d.pop("bev")
    head = {"format": FORMAT, "plugin": "dp_native", "modality": cfg.modality, "cameras": list(cfg.cameras),
            "weights": WEIGHTS, "weights_prefix": {"unet": UNET_PREFIX, "obs_encoder": ENCODER_PREFIX},
            "cond_dim": model.cond_dim, "proprio_keys": list(cfg.lowdim.proprio_keys),
            "inputs": input_specs(cfg)}
    d.pop("modality"); d.pop("cameras")
    fam = d.pop("family")
    head["family"] = fam.pop("family")
    if head["family"] != "ddpm":
        head["family_params"] = fam
    head.update(d)
    if training:
        head["training"] = training
    return head


def save_expert(model: DiffusionPolicy, out_dir: str, training: Optional[dict] = None,
                state_dict: Optional[dict] = None) -> None:
    os.makedirs(out_dir, exist_ok=True)
    sd = state_dict if state_dict is not None else model.state_dict()
    tensors = {k: v.detach().to(torch.float32) for k, v in sd.items()}
    meta = {"format": FORMAT, "modality": model.cfg.modality, "unet_prefix": UNET_PREFIX}
    save_file(tensors, os.path.join(out_dir, WEIGHTS), metadata=meta)
    with open(os.path.join(out_dir, "expert.yaml"), "w") as f:
        f.write("# omnid native Diffusion Policy expert; docs/training.md defines every key.\n")
        yaml.safe_dump(expert_dict(model, training), f, sort_keys=False, default_flow_style=None, width=100)


def load_expert(expert_dir: str) -> DiffusionPolicy:
    with open(os.path.join(expert_dir, "expert.yaml")) as f:
        d = yaml.safe_load(f)
    if d.get("plugin") != "dp_native":
        raise ValueError(f"{expert_dir}: plugin is {d.get('plugin')!r}, not dp_native")
    model = DiffusionPolicy(ExpertConfig.from_dict(d))
    tensors, _ = load_file_with_metadata(os.path.join(expert_dir, d.get("weights", WEIGHTS)))
    model.load_state_dict(tensors, strict=True)
    return model.eval()
