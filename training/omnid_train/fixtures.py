"""Parity fixtures for the C++ dp_native plugin: an expert plus reference inputs and outputs.

    python3 -m omnid_train.fixtures --out DIR [--modality rgb] [--expert EXPERT_DIR] [--batch 2]

Without --expert, DIR receives a small seeded, randomly initialised expert of that modality
(expert.yaml + weights.safetensors, a few hundred kB). In every case DIR receives parity.safetensors:

    obs.<input name>   the encode inputs, exactly as the server passes them (U8 images, F32 else)
    cond               F32 [B, cond_dim]    = encode(obs)
    x_t                F32 [B, horizon, action_dim]
    t                  I64 [B]
    level              F32 [B]              noise levels (sigma; flow: t)
    eps                F32 [B, horizon, action_dim] = predict(x_t, t, cond) for ddpm experts,
                       predict_level(x_t, level, cond) for the other families
    cotangent          F32 [B, horizon, action_dim] random
    vjp                F32 [B, horizon, action_dim] = cotangent^T d eps / d x_t (autograd, cond fixed)

computed by load_expert(DIR) in float32 on the CPU.
"""
import argparse
import math
import os

import torch

from .config import DEFAULT_CAMERAS, ExpertConfig
from .export import input_specs, load_expert, save_expert
from .policy import DiffusionPolicy
from .safetensors_format import save_file


def small_expert(modality: str, seed: int = 0) -> DiffusionPolicy:
    cfg = ExpertConfig(modality=modality, cameras=list(DEFAULT_CAMERAS[modality]))
    cfg.unet.down_dims = [16, 32]
    cfg.unet.diffusion_step_embed_dim = 16
    cfg.rgb.backbone_widths = [8, 16]
    cfg.rgb.num_kp = 8
    cfg.rgb.feature_dim = 16
    cfg.pointcloud.num_points = 64
    cfg.pointcloud.pointnet_channels = [16, 32]
    cfg.pointcloud.feature_dim = 16
    cfg.lowdim.mlp_sizes = [16, 16]
    b = cfg.bev
    b.backbone_widths, b.query_dim, b.value_dim, b.nx, b.ny = [8, 16], 16, 8, 6, 6
    b.anchors, b.heads, b.points, b.blocks, b.ffn_dim = 2, 2, 2, 2, 16
    b.self_attention, b.reduce_channels, b.feature_dim = True, [8], 16
    cfg.normalization = {"action": {"min": [-0.3, -0.3, 0.0, -1.0], "max": [0.3, 0.3, 0.4, 1.0]},
                         "proprio": {"min": [-0.3, -0.3, 0.0, -1.0], "max": [0.3, 0.3, 0.4, 1.0]},
                         "extra": {}}
    torch.manual_seed(seed)
    model = DiffusionPolicy(cfg)
    # Random, not trained: perturb every parameter so that GroupNorm/LayerNorm affine terms and
    # biases are exercised too.
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.05)
    return model.eval()


# omnid-sim's static cameras (docs/sim.md) and one above the workspace looking down, as the wrist.
CAMERA_EYES = {"front": (0.72, 0.0, 0.52), "side": (0.05, -0.72, 0.52), "wrist": (0.02, 0.0, 0.45)}


def look_at(eye, target=(0.0, 0.0, 0.06), up=(0.0, 0.0, 1.0)) -> torch.Tensor:
    """4x4 world-from-camera in OpenCV axes (x right, y down, z forward) looking at `target`."""
    eye, target, up = (torch.tensor(v, dtype=torch.float64) for v in (eye, target, up))
    z = target - eye
    z = z / z.norm()
    x = torch.linalg.cross(z, up)
    if x.norm() < 1e-6:  # looking straight down: any right vector
        x = torch.tensor([0.0, -1.0, 0.0], dtype=torch.float64)
    x = x / x.norm()
    y = torch.linalg.cross(z, x)
    m = torch.eye(4, dtype=torch.float64)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, z, eye
    return m


def camera_input(cam: str, height: int, width: int, batch: int, steps: int, g: torch.Generator) -> torch.Tensor:
    """(B, T, 20) intrinsics (45 deg vertical fov) + extrinsics, each jittered by a few mm."""
    f = (height / 2) / math.tan(math.radians(45) / 2)
    out = torch.zeros(batch, steps, 20)
    for b in range(batch):
        for t in range(steps):
            eye = torch.tensor(CAMERA_EYES.get(cam, (0.6, 0.3, 0.5))) + 0.01 * torch.randn(3, generator=g)
            out[b, t, :4] = torch.tensor([f, f, (width - 1) / 2, (height - 1) / 2])
            out[b, t, 4:] = look_at(tuple(eye.tolist())).reshape(16).to(torch.float32)
    return out


def reference_inputs(model: DiffusionPolicy, batch: int, seed: int = 0) -> dict:
    cfg = model.cfg
    g = torch.Generator().manual_seed(seed)
    t = cfg.n_obs_steps
    obs = {}
    for spec in input_specs(cfg):
        if spec["kind"] == "rgb":
            obs[spec["name"]] = torch.randint(0, 256, (batch, t, spec["height"], spec["width"], 3),
                                              generator=g, dtype=torch.uint8)
        elif spec["kind"] == "mask":  # labels 0..K, K+1 (unknown to the expert: background)
            obs[spec["name"]] = torch.randint(0, cfg.rgb.mask_labels + 2, (batch, t, spec["height"], spec["width"]),
                                              generator=g, dtype=torch.uint8)
        elif spec["kind"] == "camera":
            obs[spec["name"]] = camera_input(spec["camera"], spec["height"], spec["width"], batch, t, g)
        elif spec["kind"] == "pointcloud":
            lo, hi = torch.tensor(spec["bounds_min"]), torch.tensor(spec["bounds_max"])
            obs[spec["name"]] = lo + (hi - lo) * torch.rand(batch, t, spec["num_points"], 3, generator=g)
        else:
            obs[spec["name"]] = torch.rand(batch, t, spec["length"], generator=g) * 0.6 - 0.3
    return obs


def write_parity(expert_dir: str, out_dir: str, batch: int = 2, seed: int = 0) -> str:
    model = load_expert(expert_dir)
    obs = reference_inputs(model, batch, seed)
    g = torch.Generator().manual_seed(seed + 1)
    x_t = torch.randn(batch, model.cfg.horizon, model.cfg.action_dim, generator=g)
    t = torch.randint(0, model.cfg.schedule.num_train_timesteps, (batch,), generator=g)
    fam = model.cfg.family
    if fam.family == "flow":
        level = torch.rand(batch, generator=g)
    else:  # log-uniform over the noise levels
        lo, hi = math.log(fam.sigma_min), math.log(fam.sigma_max)
        level = torch.exp(lo + (hi - lo) * torch.rand(batch, generator=g))
    with torch.no_grad():
        cond = model.encode(obs)
    if fam.family != "ddpm" and fam.family != "flow":
        x_t = x_t * torch.sqrt(level[:, None, None] ** 2 + 1.0)
    x = x_t.clone().requires_grad_(True)
    eps = model.predict(x, t, cond) if fam.family == "ddpm" else model.predict_level(x, level, cond)
    cotangent = torch.randn(eps.shape, generator=g)
    (vjp,) = torch.autograd.grad((eps * cotangent).sum(), x)
    eps = eps.detach()
    tensors = {f"obs.{k}": v for k, v in obs.items()}
    tensors.update({"cond": cond, "x_t": x_t, "t": t.to(torch.int64), "eps": eps, "level": level,
                    "cotangent": cotangent, "vjp": vjp})
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, "parity.safetensors")
    save_file(tensors, path, metadata={"format": "omnid-dp-native-parity/1", "modality": model.cfg.modality})
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--modality", default="rgb", choices=["state", "rgb", "depth", "pointcloud", "bev"])
    ap.add_argument("--expert", default=None, help="an existing expert folder to use instead")
    ap.add_argument("--batch", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    if a.expert:
        expert_dir = a.expert
    else:
        expert_dir = a.out
        save_expert(small_expert(a.modality, a.seed), expert_dir, {"note": "random parity fixture"})
    print(write_parity(expert_dir, a.out, a.batch, a.seed))


if __name__ == "__main__":
    main()
