"""Train one native expert on demonstrations and export it.

    PYTHONPATH=training python3 -m omnid_train --data demos.hdf5 --modality rgb --out DIR

DIR receives: train_log.csv (step, loss, lr, ema_decay, elapsed_s), loss.png, checkpoint.pt (the
latest; --resume continues from it with optimizer, LR schedule, EMA and RNG state), and the
exported expert (expert.yaml + weights.safetensors, EMA weights), plus eval.json.
"""
import argparse
import csv
import json
import math
import os
import time

import numpy as np
import torch

from .config import DEFAULT_CAMERAS, MODALITIES, ExpertConfig
from .dataset import SequenceDataset, lowdim_keys_in
from .ema import EMAModel
from .export import save_expert
from .families import FAMILIES
from .harness import (CHECKPOINT, LOG, CsvLog, Rngs, Session, load_checkpoint, restore_args, save_checkpoint,
                      seed_everything)
from .objectives import make_objective, warm_start_config
from .policy import DiffusionPolicy

# Steps and batch size per modality that fit 90 minutes on 2 CPU cores (docs/training.md, timings).
DEFAULT_STEPS = {"state": 8000, "rgb": 3000, "depth": 4000, "pointcloud": 4000, "bev": 4000}
DEFAULT_BATCH = {"state": 256, "rgb": 64, "depth": 64, "pointcloud": 64, "bev": 32}
# What a resumed session may change; every other argument comes back from the checkpoint.
RESUMABLE_CHANGES = ("steps", "stop_at", "time_limit_min", "threads", "no_progress", "resume", "ckpt_every",
                     "export_every", "log_every", "eval_samples", "out", "data")


def parse_args(argv=None):
    ap = argparse.ArgumentParser(prog="omnid_train", description="Train one native diffusion-policy expert.")
    ap.add_argument("--data", required=True, help="robomimic-layout HDF5 file")
    ap.add_argument("--modality", choices=MODALITIES, default=None, help="required unless --init-from")
    ap.add_argument("--cameras", default=None, help="comma-separated; default per modality")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--steps", type=int, default=None, help="optimizer steps (default per modality)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--resume", action="store_true", help="continue from DIR/checkpoint.pt")
    ap.add_argument("--stop-at", type=int, default=None,
                    help="checkpoint and exit after this step (split a run over sessions; --resume goes on)")
    ap.add_argument("--time-limit-min", type=float, default=90.0,
                    help="wall-clock safety net per session: past it, checkpoint, export and stop "
                         "(--resume finishes the schedule); 0 = none")
    ap.add_argument("--batch-size", type=int, default=None)
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--weight-decay", type=float, default=1e-6)
    ap.add_argument("--warmup-steps", type=int, default=500, help="capped at 10%% of --steps")
    ap.add_argument("--ema-power", type=float, default=0.75)
    ap.add_argument("--horizon", type=int, default=16)
    ap.add_argument("--n-obs-steps", type=int, default=2)
    ap.add_argument("--n-action-steps", type=int, default=8)
    ap.add_argument("--dt", type=float, default=0.1)
    ap.add_argument("--backbone", choices=("unet", "transformer"), default=None,
                    help="noise-prediction network: Diffusion Policy's U-Net (default) or an adaLN-Zero diffusion "
                         "transformer; with --init-from an expert of the other backbone, its observation encoder "
                         "is kept and the new network starts from its own initialization")
    ap.add_argument("--n-emb", type=int, default=None, help="transformer width (default 128)")
    ap.add_argument("--n-layer", type=int, default=None, help="transformer blocks (default 6)")
    ap.add_argument("--n-head", type=int, default=None, help="transformer attention heads (default 4)")
    ap.add_argument("--down-dims", default=None, help="U-Net widths, e.g. 48,96,192")
    ap.add_argument("--kernel-size", type=int, default=None)
    ap.add_argument("--step-embed-dim", type=int, default=None)
    ap.add_argument("--image-size", default=None, help="HxW the server resizes images to, e.g. 84x84")
    ap.add_argument("--crop", default=None, help="HxW crop, e.g. 76x76")
    ap.add_argument("--rgb-widths", default=None, help="ResNet widths, e.g. 16,32,64")
    ap.add_argument("--num-kp", type=int, default=None, help="spatial-softmax keypoints")
    ap.add_argument("--feature-dim", type=int, default=None, help="per-camera / point-cloud feature size")
    ap.add_argument("--pointnet-channels", default=None, help="e.g. 32,64,128")
    ap.add_argument("--num-points", type=int, default=None)
    ap.add_argument("--bounds", default=None, help="xmin,ymin,zmin,xmax,ymax,zmax (metres, world)")
    ap.add_argument("--extra-keys", default="",
                    help="low-dim obs keys beyond proprio, e.g. object (privileged state: the client must "
                         "send them as Observation.extra); default none")
    ap.add_argument("--mask-labels", type=int, default=None,
                    help="rgb: read each camera's semantic mask, labels 1..K as input channels "
                         "(demos from omnid-sim --masks; lift 1, stack 2)")
    ap.add_argument("--mask-dropout", type=float, default=0.15,
                    help="with --mask-labels: per frame and label, blank that label's mask in training")
    ap.add_argument("--rgb-dropout", type=float, default=0.0,
                    help="with masks: per frame, blank the RGB channels in training with this probability "
                         "(the masks kept)")
    ap.add_argument("--hires-factor", type=int, default=None,
                    help="rgb: also read each camera at K times the image size through a lighter backbone, "
                         "fused FPN-style (demos rendered at K x, e.g. omnid-sim demos --camera-size front=168)")
    ap.add_argument("--color-jitter", default=None, metavar="B,C,S,H",
                    help="rgb: per-frame colour jitter in training (brightness, contrast, saturation, hue as a "
                         "fraction of a turn), e.g. 0.3,0.3,0.3,0.05")
    ap.add_argument("--no-proprio", action="store_true", help="vision only (rgb/depth/pointcloud)")
    ap.add_argument("--max-demos", type=int, default=None)
    ap.add_argument("--pad-after", type=int, default=None,
                    help="training windows run this many frames past each episode's end (default "
                         "n_action_steps - 1, Diffusion Policy's; horizon - 1 makes every frame an "
                         "observation, which a task whose last action is its goal needs: stack's release)")
    ap.add_argument("--log-every", type=int, default=10)
    ap.add_argument("--ckpt-every", type=int, default=500)
    ap.add_argument("--eval-samples", type=int, default=32, help="windows sampled for eval.json (0: none)")
    ap.add_argument("--objective", choices=FAMILIES, default="ddpm",
                    help="the model family trained: ddpm (epsilon), edm (EDM-preconditioned denoiser), "
                         "consistency (distilled from --distill-from), flow (rectified-flow velocity)")
    ap.add_argument("--init-from", default=None,
                    help="warm start from this expert folder: its configuration, normalization and "
                         "weights (encoder and U-Net); --modality and sizes are taken from it")
    ap.add_argument("--refit-normalization", action="store_true",
                    help="with --init-from: fit the action and proprio ranges to --data instead of "
                         "keeping the source expert's (warm-starting from an expert of another task)")
    ap.add_argument("--action-normalization-from", default=None, metavar="DIR",
                    help="take the action range from this expert folder's expert.yaml instead of the "
                         "data, so that the new expert composes with it (the server composes only "
                         "experts that normalize actions alike)")
    ap.add_argument("--distill-from", default=None,
                    help="consistency: the edm teacher's expert folder (also the warm start)")
    ap.add_argument("--freeze-encoder", action="store_true",
                    help="keep the observation encoder fixed (with --init-from / --distill-from: the "
                         "teacher's features), training the U-Net only")
    ap.add_argument("--freeze-backbone", action="store_true",
                    help="rgb / bev: keep the image backbone(s) fixed (a warm start's), training the rest of "
                         "the encoder and the network; its backward pass, most of a BEV step's after the "
                         "fused sampling, is skipped (docs/training.md, BEV training cost)")
    ap.add_argument("--export-every", type=int, default=0,
                    help="also export the EMA expert every N steps to OUT/at_<step>/ (a curve of success "
                         "against windows seen); 0: only at the end")
    ap.add_argument("--bins", type=int, default=40, help="consistency: Karras discretization of the ODE")
    ap.add_argument("--target-ema", type=float, default=0.95, help="consistency: the target network's EMA")
    ap.add_argument("--cm-loss", choices=("mse", "pseudo_huber"), default="mse",
                    help="consistency: distance between student and target (Imit-Diff found MSE better)")
    ap.add_argument("--sigma-max", type=float, default=None, help="edm/consistency: largest noise level")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--no-progress", action="store_true")
    return ap.parse_args(argv)


def widen_inputs(src: dict, dst: dict) -> dict:
    """src's weights for dst's shapes: a first convolution with more input channels in dst (mask
    channels added to a warm-started RGB expert) keeps src's colour filters and starts the new
    channels at zero, so the widened expert first predicts exactly what src does; a high-resolution
    path in dst that src lacks keeps dst's initialization."""
    out = dict(src)
    for k, w in src.items():
        d = dst.get(k)
        if (d is not None and w.ndim == 4 and d.shape[1] > w.shape[1]
                and d.shape[:1] + d.shape[2:] == w.shape[:1] + w.shape[2:]):
            wide = torch.zeros_like(d)
            wide[:, :w.shape[1]] = w
            out[k] = wide
    # A dual-resolution path added to an RGB expert (--hires-factor): its high-resolution backbone
    # and lateral convolution start as dst initialized them (the lateral at zero), so the expert
    # first ignores the high view (docs/training.md, "Dual-resolution experts").
    for k, d in dst.items():
        if k not in src and (".hires." in k or ".lateral." in k):
            out[k] = d
    return out


def set_transformer_sizes(cfg: ExpertConfig, a) -> None:
    for k in ("n_emb", "n_layer", "n_head"):
        if getattr(a, k):
            setattr(cfg.transformer, k, getattr(a, k))


def swap_backbone(cfg: ExpertConfig, a) -> bool:
    """--init-from an expert with --backbone naming the other network: the warm-started expert keeps
    the source's observation encoder (and normalization) and gets a fresh noise-prediction network.
    True when the denoiser was swapped."""
    if not a.backbone or a.backbone == cfg.backbone:
        return False
    if a.distill_from:
        raise SystemExit(f"--backbone {a.backbone}: a consistency student keeps its teacher's network "
                         f"({cfg.backbone}); distill from a {a.backbone} teacher instead")
    cfg.backbone = a.backbone
    set_transformer_sizes(cfg, a)
    return True


def encoder_from(src: dict, dst: dict) -> dict:
    """dst's weights with every observation-encoder tensor taken from src (a backbone swap)."""
    out = dict(dst)
    for k, w in src.items():
        if not k.startswith("noise_pred_net."):
            out[k] = w
    return out


def build_config(a, data_path: str) -> ExpertConfig:
    cfg = ExpertConfig(modality=a.modality, horizon=a.horizon, n_obs_steps=a.n_obs_steps,
                       n_action_steps=a.n_action_steps, dt=a.dt)
    cfg.cameras = ([c for c in a.cameras.split(",") if c] if a.cameras is not None
                   else list(DEFAULT_CAMERAS[a.modality]))
    if a.modality != "state" and not cfg.cameras:
        raise SystemExit(f"--modality {a.modality} needs --cameras")
    cfg.backbone = a.backbone or "unet"
    set_transformer_sizes(cfg, a)
    if a.down_dims:
        cfg.unet.down_dims = [int(x) for x in a.down_dims.split(",")]
    if a.kernel_size:
        cfg.unet.kernel_size = a.kernel_size
    if a.step_embed_dim:
        cfg.unet.diffusion_step_embed_dim = a.step_embed_dim
    ints = lambda text: [int(x) for x in text.split(",")]  # noqa: E731
    hw = lambda text: [int(x) for x in text.lower().split("x")]  # noqa: E731
    if a.image_size:
        cfg.rgb.image_height, cfg.rgb.image_width = hw(a.image_size)
    if a.crop:
        cfg.rgb.crop_height, cfg.rgb.crop_width = hw(a.crop)
    if a.rgb_widths:
        cfg.rgb.backbone_widths = ints(a.rgb_widths)
    if a.num_kp:
        cfg.rgb.num_kp = a.num_kp
    if a.feature_dim:
        cfg.rgb.feature_dim = cfg.pointcloud.feature_dim = a.feature_dim
    if a.pointnet_channels:
        cfg.pointcloud.pointnet_channels = ints(a.pointnet_channels)
    if a.num_points:
        cfg.pointcloud.num_points = a.num_points
    if a.bounds:
        b = [float(x) for x in a.bounds.split(",")]
        cfg.pointcloud.bounds_min, cfg.pointcloud.bounds_max = b[:3], b[3:]
    keys = lowdim_keys_in(data_path)
    proprio = cfg.lowdim.proprio_keys
    missing = [k for k in proprio if k not in keys]
    if missing:
        raise SystemExit(f"{data_path}: obs lacks proprio keys {missing}")
    cfg.lowdim.extra_keys = [k for k in a.extra_keys.split(",") if k]
    unknown = [k for k in cfg.lowdim.extra_keys if k not in keys]
    if unknown:
        raise SystemExit(f"{data_path}: obs lacks --extra-keys {unknown} (low-dim keys: {keys})")
    cfg.lowdim.use_proprio = not a.no_proprio
    if a.modality == "state" and not cfg.lowdim.use_proprio and not cfg.lowdim.extra_keys:
        raise SystemExit("a state expert needs proprio or --extra-keys")
    return cfg


def image_backbones(model: DiffusionPolicy) -> list:
    """The image backbones --freeze-backbone fixes: every RGB camera's (and its high-resolution one)
    and the BEV encoder's shared one."""
    enc = model.obs_encoder
    out = []
    if hasattr(enc, "rgb"):
        for m in enc.rgb.values():
            out += [m.backbone] + ([m.hires] if m.hires_factor else [])
    if hasattr(enc, "bev"):
        out.append(enc.bev.backbone)
    return out


def export_along_the_way(ema: EMAModel, cfg: ExpertConfig, out_dir: str, step: int, batch_size: int) -> None:
    """The EMA expert at `step`, exported as a servable folder (no loss plot, no eval.json)."""
    m = ema.averaged_model
    m.set_normalization(cfg.normalization)
    save_expert(m, out_dir, {"objective": cfg.family.family, "steps": step, "batch_size": batch_size,
                             "windows_this_run": step * batch_size, "along_the_way": True})


def _base(path):
    """A folder's name only: expert.yaml must not record paths of the machine it was made on."""
    return os.path.basename(os.path.normpath(path)) if path else None


def cosine_with_warmup(warmup: int, total: int):
    """diffusers' get_cosine_schedule_with_warmup (num_cycles 0.5) as a LambdaLR factor."""
    def f(step):
        if step < warmup:
            return step / max(1, warmup)
        progress = (step - warmup) / max(1, total - warmup)
        return max(0.0, 0.5 * (1.0 + math.cos(math.pi * progress)))
    return f


def plot_losses(csv_path: str, png_path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    steps, losses = [], []
    with open(csv_path) as f:
        for row in csv.DictReader(f):
            steps.append(int(row["step"]))
            losses.append(float(row["loss"]))
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(steps, losses, lw=1)
    ax.set_xlabel("step")
    ax.set_ylabel("training loss")
    ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    ax.set_title(os.path.basename(os.path.dirname(os.path.abspath(png_path))))
    fig.tight_layout()
    fig.savefig(png_path, dpi=100)
    plt.close(fig)


def evaluate(model: DiffusionPolicy, ds: SequenceDataset, n: int, seed: int) -> dict:
    """Sampled chunk vs demonstrated chunk on n training windows, normalized action space."""
    rng = np.random.default_rng(seed + 7)
    ids = rng.integers(0, len(ds), n)
    obs, actions = ds.batch(ids)
    gen = torch.Generator().manual_seed(seed + 7)
    model.eval()
    pred = model.sample(obs, gen)
    err = (model.normalize_action(pred) - model.normalize_action(actions)) ** 2
    k = model.cfg.n_action_steps
    start = model.cfg.n_obs_steps - 1
    return {"samples": n, "mse_horizon": float(err.mean()),
            "mse_executed": float(err[:, start:start + k].mean())}


def action_normalization_of(expert_dir: str, cfg: ExpertConfig) -> dict:
    """The action min/max of the expert in expert_dir, checked against this expert's action_dim."""
    import yaml
    path = os.path.join(expert_dir, "expert.yaml")
    if not os.path.exists(path):
        raise SystemExit(f"--action-normalization-from: no {path}")
    with open(path) as f:
        norm = (yaml.safe_load(f) or {}).get("normalization") or {}
    action = norm.get("action")
    if not action or len(action.get("min", [])) != cfg.action_dim or len(action.get("max", [])) != cfg.action_dim:
        raise SystemExit(f"--action-normalization-from: {path} has no normalization.action of "
                         f"{cfg.action_dim} dimensions (this expert's action_dim)")
    return {"min": [float(x) for x in action["min"]], "max": [float(x) for x in action["max"]]}


def main(argv=None) -> dict:
    a = parse_args(argv)
    torch.set_num_threads(max(1, a.threads))
    os.makedirs(a.out, exist_ok=True)
    ckpt_path = os.path.join(a.out, CHECKPOINT)
    log_path = os.path.join(a.out, LOG)
    ckpt = None
    swapped = False
    if a.resume:
        if not os.path.exists(ckpt_path):
            raise SystemExit(f"--resume: no {ckpt_path}")
        ckpt = load_checkpoint(ckpt_path)
        cfg = ExpertConfig.from_dict(ckpt["config"])
        saved = ckpt["args"]
        total_steps = a.steps if a.steps is not None else saved["total_steps"]
        batch_size, seed = saved["batch_size"], saved["seed"]
        lr, wd, warmup, ema_power = saved["lr"], saved["weight_decay"], saved["warmup"], saved["ema_power"]
        if "cli" in ckpt:  # every argument of the first session
            restore_args(a, ckpt["cli"], RESUMABLE_CHANGES)
        else:  # checkpoints written before the harness kept these only
            restore_args(a, {k: v for k, v in saved.items() if k in (
                "init_from", "distill_from", "freeze_encoder", "bins", "target_ema", "cm_loss", "pad_after",
                "refit_normalization", "action_normalization_from")}, RESUMABLE_CHANGES)
        a.objective = cfg.family.family
    else:
        if a.objective == "consistency" and not a.distill_from:
            raise SystemExit("--objective consistency needs --distill-from TEACHER_DIR")
        if a.distill_from and a.objective != "consistency":
            raise SystemExit("--distill-from trains a consistency student: add --objective consistency")
        init = a.init_from or a.distill_from
        if init is None and a.modality is None:
            raise SystemExit("--modality is required (or --init-from an expert folder)")
        cfg = warm_start_config(init, a) if init else build_config(a, a.data)
        swapped = bool(init) and swap_backbone(cfg, a)
        if a.refit_normalization:
            if not init:
                raise SystemExit("--refit-normalization: only with --init-from (a new expert always fits its data)")
            cfg.normalization = None
        if a.mask_labels is not None:
            if cfg.modality != "rgb":
                raise SystemExit(f"--mask-labels: only rgb experts read masks, not {cfg.modality}")
            cfg.rgb.mask_labels, cfg.rgb.mask_dropout = a.mask_labels, a.mask_dropout
        if a.color_jitter:
            if cfg.modality != "rgb":
                raise SystemExit(f"--color-jitter: only rgb experts jitter their images, not {cfg.modality}")
            vals = [float(v) for v in a.color_jitter.split(",")]
            if len(vals) != 4 or any(v < 0 for v in vals):
                raise SystemExit("--color-jitter: expected four non-negative numbers B,C,S,H")
            cfg.rgb.color_jitter = vals
        if a.rgb_dropout:
            if cfg.modality != "rgb" or not cfg.rgb.mask_labels:
                raise SystemExit("--rgb-dropout: only rgb experts with masks (--mask-labels) blank their colours")
            if not 0 < a.rgb_dropout < 1:
                raise SystemExit(f"--rgb-dropout: expected a probability in (0, 1), got {a.rgb_dropout}")
            cfg.rgb.rgb_dropout = a.rgb_dropout
        if a.hires_factor:
            if cfg.modality != "rgb":
                raise SystemExit(f"--hires-factor: only rgb experts read a second resolution, not {cfg.modality}")
            cfg.rgb.hires_factor = a.hires_factor
            if a.crop:
                cfg.rgb.crop_height, cfg.rgb.crop_width = [int(x) for x in a.crop.lower().split("x")]
        cfg.family.family = a.objective
        if a.sigma_max:
            cfg.family.sigma_max = a.sigma_max
        a.modality = cfg.modality
        total_steps = a.steps if a.steps is not None else DEFAULT_STEPS[a.modality]
        batch_size = a.batch_size or DEFAULT_BATCH[a.modality]
        seed, lr, wd, ema_power = a.seed, a.lr, a.weight_decay, a.ema_power
        warmup = min(a.warmup_steps, total_steps // 10)

    seed_everything(seed)
    t0 = time.time()
    ds = SequenceDataset(a.data, cfg, max_demos=a.max_demos, pad_after=a.pad_after)
    if cfg.normalization is None:
        cfg.normalization = ds.normalization()
        cfg.action_dim = ds.data["actions"].shape[1]
        cfg.proprio_dim = ds.data["proprio"].shape[1]
        cfg.extra_dims = {k: int(ds.data[k].shape[1]) for k in cfg.lowdim.extra_keys}
    if a.action_normalization_from and ckpt is None:
        cfg.normalization = dict(cfg.normalization, action=action_normalization_of(a.action_normalization_from, cfg))
    load_s = time.time() - t0

    model = DiffusionPolicy(cfg)
    if ckpt is None and (a.init_from or a.distill_from):
        from .export import load_expert
        src = load_expert(a.init_from or a.distill_from)
        state = src.state_dict()
        if swapped:
            state = encoder_from(state, model.state_dict())
        model.load_state_dict(widen_inputs(state, model.state_dict()), strict=True)
    if a.freeze_encoder:
        model.obs_encoder.requires_grad_(False)
    if a.freeze_backbone:
        backbones = image_backbones(model)
        if not backbones:
            raise SystemExit(f"--freeze-backbone: a {cfg.modality} expert has no image backbone")
        for b in backbones:
            b.requires_grad_(False)
    objective = make_objective(model, a)
    ema = EMAModel(model, power=ema_power)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=lr, betas=(0.95, 0.999), eps=1e-8, weight_decay=wd)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, cosine_with_warmup(warmup, total_steps))
    rngs = Rngs(seed)
    gen, np_rng = rngs.gen, rngs.np
    step = 0
    elapsed_before = 0.0
    if ckpt is not None:
        model.load_state_dict(ckpt["model"])
        ema.load_state_dict(ckpt["ema"])
        opt.load_state_dict(ckpt["optimizer"])
        sched.load_state_dict(ckpt["lr_scheduler"])
        rngs.restore(ckpt["rng"])
        if "objective" in ckpt:
            objective.load_state_dict(ckpt["objective"])
        step = ckpt["step"]
        elapsed_before = ckpt.get("elapsed_s", 0.0)

    run_args = {"total_steps": total_steps, "batch_size": batch_size, "seed": seed, "lr": lr,
                "weight_decay": wd, "warmup": warmup, "ema_power": ema_power,
                "init_from": a.init_from, "distill_from": a.distill_from,
                "freeze_encoder": a.freeze_encoder, "bins": a.bins, "target_ema": a.target_ema,
                "cm_loss": a.cm_loss, "pad_after": a.pad_after,
                "refit_normalization": a.refit_normalization,
                "action_normalization_from": a.action_normalization_from}
    n_params = sum(p.numel() for p in model.parameters())
    cli = dict(vars(a))
    log = CsvLog(log_path, ["step", "loss", "lr", "ema_decay", "elapsed_s"], step if ckpt is not None else None)
    desc = cfg.modality if cfg.family.family == "ddpm" else f"{cfg.modality} {cfg.family.family}"
    session = Session(total=total_steps, start=step, stop=a.stop_at, time_limit_min=a.time_limit_min,
                      since=time.time() - load_s, progress=not a.no_progress, desc=desc)

    def checkpoint():
        save_checkpoint(ckpt_path, {
            "step": session.step, "model": model.state_dict(), "ema": ema.state_dict(),
            "optimizer": opt.state_dict(), "lr_scheduler": sched.state_dict(),
            "rng": rngs.state(), "config": cfg.to_dict(), "args": run_args, "cli": cli,
            "objective": objective.state_dict(),
            "elapsed_s": elapsed_before + session.elapsed()})

    model.train()
    window = []
    for step in session:
        ids = np_rng.integers(0, len(ds), batch_size)
        obs, actions = ds.batch(ids, np_rng)
        loss = objective(obs, actions, gen)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        ema.step(model)
        objective.after_step()
        window.append(loss.item())
        if step % a.log_every == 0 or step == total_steps:
            log.row([step, f"{np.mean(window):.6g}", f"{sched.get_last_lr()[0]:.6g}",
                     f"{ema.decay:.6g}", f"{elapsed_before + session.elapsed():.2f}"])
            window = []
        session.postfix(loss=f"{loss.item():.4f}")
        if step % a.ckpt_every == 0 and step < total_steps:
            checkpoint()
        if a.export_every and step % a.export_every == 0 and step < total_steps:
            export_along_the_way(ema, cfg, os.path.join(a.out, f"at_{step}"), step, batch_size)
    step, timed_out = session.step, session.timed_out
    log.close()
    train_s = session.elapsed()
    checkpoint()
    if step < total_steps and not timed_out:
        print(json.dumps({"stopped_at": step, "total_steps": total_steps, "checkpoint": ckpt_path}))
        return {"stopped_at": step}
    if timed_out:
        print(f"omnid_train: --time-limit-min {a.time_limit_min} reached at step {step} of {total_steps}; "
              f"exporting; --resume finishes the schedule", flush=True)
    plot_losses(log_path, os.path.join(a.out, "loss.png"))

    ema_model = ema.averaged_model
    ema_model.set_normalization(cfg.normalization)
    training = {"objective": cfg.family.family, "init_from": _base(a.init_from),
                "distill_from": _base(a.distill_from), "freeze_encoder": bool(a.freeze_encoder),
                "freeze_backbone": bool(a.freeze_backbone), "steps": step, "total_steps": total_steps, "batch_size": batch_size, "seed": seed, "lr": lr, "warmup_steps": warmup,
                "ema_power": ema_power, "dataset": ",".join(os.path.basename(x) for x in a.data.split(",")), "episodes": len(ds.episode_lengths),
                "windows": len(ds), "pad_after": ds.pad_after, "parameters": n_params}
    if a.refit_normalization:
        training["refit_normalization"] = True
    if a.action_normalization_from:
        training["action_normalization_from"] = _base(a.action_normalization_from)
    save_expert(ema_model, a.out, training)
    summary = {"steps": step, "total_steps": total_steps, "parameters": n_params, "load_s": round(load_s, 2),
               "train_s_this_run": round(train_s, 2)}
    if a.eval_samples > 0:
        summary["eval"] = evaluate(ema_model, ds, a.eval_samples, seed)
    with open(os.path.join(a.out, "eval.json"), "w") as f:
        json.dump(summary, f, indent=2)
    print(json.dumps(summary))
    return summary
