"""Writes the dp_native parity fixtures: seeded random experts and load_expert's own outputs.

    PYTHONPATH=training python3 plugins/dp_native/tests/make_parity_fixtures.py --out DIR

DIR/<case>/ gets expert.yaml, weights.safetensors and parity.safetensors (omnid_train.fixtures'
format). Cases: the five modalities (bev with BEV self-attention) as omnid_train.fixtures builds them, an RGB expert with a
non-square image and crop, an RGB expert that reads two-label semantic masks, a dual-resolution RGB expert (with a mask), an RGB expert and a consistency point-cloud
expert on the diffusion transformer backbone, a state expert that also reads an extra key, state / rgb / pointcloud
experts with omnid_train's default (training) sizes, one expert of each few-step family (edm,
consistency, flow), the state expert with its
U-Net tensors under a Diffusion Policy workspace's `model.` prefix, and a folder with one tensor
removed (for the refusal test). Without torch it prints SKIP and writes nothing.
"""
import argparse
import os
import shutil
import sys

try:
    import torch
    import yaml
    from omnid_train import fixtures
    from omnid_train.export import save_expert
    from omnid_train.safetensors_format import load_file_with_metadata, save_file
except ImportError as e:  # the C++ tests then skip
    print(f"SKIP: {e}")
    sys.exit(0)


def variant(modality, seed, edit):
    model = fixtures.small_expert(modality, seed)
    cfg = model.cfg
    edit(cfg)
    torch.manual_seed(seed)
    model = fixtures.DiffusionPolicy(cfg)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.05)
    return model.eval()


def nonsquare(cfg):
    cfg.rgb.image_height, cfg.rgb.image_width = 40, 48
    cfg.rgb.crop_height, cfg.rgb.crop_width = 33, 40
    cfg.cameras = ["front"]


def with_extra(cfg):
    cfg.lowdim.extra_keys = ["object"]
    cfg.extra_dims = {"object": 3}
    cfg.normalization["extra"] = {"object": {"min": [-0.5, -0.5, 0.0], "max": [0.5, 0.5, 0.2]}}
    cfg.unet.down_dims = [16, 32, 64]


def transformer(family):
    def edit(cfg):
        cfg.backbone = "transformer"
        cfg.transformer.n_emb, cfg.transformer.n_layer, cfg.transformer.n_head = 32, 2, 4
        cfg.family.family = family
    return edit


def dual_resolution(cfg):
    cfg.rgb.hires_factor = 2
    cfg.rgb.image_height, cfg.rgb.image_width = 36, 40
    cfg.rgb.crop_height, cfg.rgb.crop_width = 32, 32  # maps 8 x 8 (low) and 16 x 16 (high)
    cfg.rgb.hires_widths = [8, 8]  # rgb.backbone_widths [8, 16]: both stride 4
    cfg.rgb.mask_labels = 1


def with_masks(cfg):
    cfg.rgb.mask_labels = 2  # stack's red cube and blue block


def default_size(modality, seed):
    cfg = fixtures.ExpertConfig(modality=modality, cameras=list(fixtures.DEFAULT_CAMERAS[modality]))
    cfg.normalization = fixtures.small_expert("state").cfg.normalization
    torch.manual_seed(seed)
    model = fixtures.DiffusionPolicy(cfg)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.02)
    return model.eval()


def write_case(root, name, model, batch):
    out = os.path.join(root, name)
    save_expert(model, out, {"note": "random parity fixture"})
    fixtures.write_parity(out, out, batch=batch, seed=1)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    torch.set_num_threads(1)
    os.makedirs(a.out, exist_ok=True)
    for m in ["state", "rgb", "depth", "pointcloud", "bev"]:
        write_case(a.out, m, fixtures.small_expert(m, seed=3), batch=3)
    write_case(a.out, "rgb_nonsquare", variant("rgb", 4, nonsquare), batch=2)
    write_case(a.out, "state_extra", variant("state", 5, with_extra), batch=3)
    write_case(a.out, "rgb_mask", variant("rgb", 6, with_masks), batch=3)
    write_case(a.out, "rgb_dual_resolution", variant("rgb", 9, dual_resolution), batch=2)
    # The diffusion transformer backbone (ddpm, and the consistency family on it).
    write_case(a.out, "rgb_dit", variant("rgb", 7, transformer("ddpm")), batch=3)
    write_case(a.out, "pointcloud_dit_consistency", variant("pointcloud", 8, transformer("consistency")), batch=3)
    for i, m in enumerate(["state", "rgb", "pointcloud", "bev"]):
        write_case(a.out, f"{m}_default_size", default_size(m, 10 + i), batch=2)
    # The few-step families: D(x, sigma) (edm, consistency) and the velocity (flow).
    for name, m, fam, seed in [("pointcloud_edm", "pointcloud", "edm", 20), ("rgb_consistency", "rgb", "consistency", 21),
                               ("state_flow", "state", "flow", 22)]:
        write_case(a.out, name, variant(m, seed, lambda cfg, fam=fam: setattr(cfg.family, "family", fam)), batch=3)

    # The state expert with the U-Net under `model.` (a DP workspace checkpoint's prefix).
    src, dst = os.path.join(a.out, "state"), os.path.join(a.out, "state_dp_prefix")
    shutil.rmtree(dst, ignore_errors=True)
    shutil.copytree(src, dst)
    tensors, meta = load_file_with_metadata(os.path.join(src, "weights.safetensors"))
    renamed = {("model." + k[len("noise_pred_net."):] if k.startswith("noise_pred_net.") else k): v
               for k, v in tensors.items()}
    save_file(renamed, os.path.join(dst, "weights.safetensors"), metadata=meta)
    with open(os.path.join(dst, "expert.yaml")) as f:
        d = yaml.safe_load(f)
    d["weights_prefix"]["unet"] = "model."
    with open(os.path.join(dst, "expert.yaml"), "w") as f:
        yaml.safe_dump(d, f, sort_keys=False)

    # A folder whose weights lack one U-Net tensor.
    bad = os.path.join(a.out, "state_missing_tensor")
    shutil.rmtree(bad, ignore_errors=True)
    shutil.copytree(src, bad)
    del tensors["noise_pred_net.mid_modules.1.cond_encoder.1.bias"]
    save_file(tensors, os.path.join(bad, "weights.safetensors"), metadata=meta)
    print(a.out)


if __name__ == "__main__":
    main()
