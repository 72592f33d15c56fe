"""A learned gate for a policy of frozen experts: soft gating over the experts' conditions.

    PYTHONPATH=training python3 -m omnid_train.gate --experts DIR1,DIR2,DIR3 \
        --data demos_nominal.hdf5,demos_lighting.hdf5,... --out GATE_DIR [--steps N] [--seed S]

The gate is a small MLP on the concatenation of each expert's observation features (the first
expert.yaml `cond_dim` entries of its condition, i.e. `load_expert(dir).encode(obs)`), followed by a
softmax over the experts: the soft gating of Multi-Modal Policy Consensus. It is trained, with the
experts frozen, on the denoising loss of the composed prediction

    eps = sum_i g_i(obs) eps_i(x_t, t, cond_i),    loss = MSE(eps, true noise)

over demonstrations recorded under several omnid-sim variants, so that it learns which expert to
trust under each shift. Each expert is dropped at random per row (`--drop-prob`, at least one kept):
a dropped expert's features are zeroed, its mask bit is 0 and the softmax runs over the rest, as the
plugin does when the server passes a NULL condition (modality missing).

Network (plugins/gate_learned implements exactly this; docs/gates.md):

    z_i = m_i * (f_i - mean_i) / std_i            f_i: expert i's features, m_i in {0, 1}
    x   = [z_1, ..., z_E, m_1, ..., m_E]
    h   = ReLU(layers.k(h)) for every hidden layer, logits = layers.last(h) / temperature
    g   = softmax over {i : m_i = 1} of logits, 0 elsewhere

GATE_DIR receives gate.yaml, weights.safetensors, train_log.csv, loss.png, eval.json and
checkpoint.pt (--resume continues from it).
"""
import argparse
import csv
import json
import os
import time
from typing import List, Optional

import numpy as np
import torch

from .dataset import SequenceDataset
from .export import load_expert
from .gate_model import FORMAT, WEIGHTS, LearnedGate, load_gate, save_gate  # noqa: F401 (re-exported)
from .harness import CHECKPOINT, LOG, CsvLog, Rngs, Session, load_checkpoint, save_checkpoint, seed_everything


def parse_args(argv=None):
    ap = argparse.ArgumentParser(prog="omnid_train.gate", description="Train a learned gate over frozen experts.")
    ap.add_argument("--experts", required=True, help="comma-separated expert folders (expert.yaml + weights)")
    ap.add_argument("--names", default=None,
                    help="comma-separated expert names as the policy lists them (default: folder names)")
    ap.add_argument("--data", required=True, help="comma-separated HDF5 demo files (one per variant)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--steps", type=int, default=800)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--weight-decay", type=float, default=1e-4)
    ap.add_argument("--hidden", default="64,64", help="hidden layer sizes ('' for a linear gate)")
    ap.add_argument("--temperature", type=float, default=1.0)
    ap.add_argument("--drop-prob", type=float, default=0.2, help="per-row probability of dropping each expert")
    ap.add_argument("--max-demos", type=int, default=None, help="per data file")
    ap.add_argument("--stats-windows", type=int, default=256, help="windows per file for feature statistics")
    ap.add_argument("--eval-windows", type=int, default=64, help="windows per file for eval.json (0: none)")
    ap.add_argument("--log-every", type=int, default=10)
    ap.add_argument("--ckpt-every", type=int, default=200)
    ap.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    ap.add_argument("--time-limit-min", type=float, default=0.0,
                    help="past M minutes of training, checkpoint, export and stop (--resume goes on); 0 = none")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--no-progress", action="store_true")
    return ap.parse_args(argv)


class Data:
    """Per data file, one SequenceDataset per expert over the same windows."""

    def __init__(self, paths: List[str], experts: list, max_demos: Optional[int]):
        self.paths = paths
        self.sets = []  # [file][expert]
        for p in paths:
            row = [SequenceDataset(p, e.cfg, max_demos=max_demos) for e in experts]
            n = {len(d) for d in row}
            if len(n) != 1:
                raise SystemExit(f"{p}: the experts see different windows {sorted(n)}; they must share "
                                 "horizon, n_obs_steps and n_action_steps")
            self.sets.append(row)

    def batch(self, f: int, ids: np.ndarray, rng: np.random.Generator):
        obs = [d.batch(ids, rng)[0] for d in self.sets[f]]
        d0 = self.sets[f][0]
        actions = torch.from_numpy(d0.data["actions"][d0.windows[ids]])
        return obs, actions

    def sample(self, n: int, rng: np.random.Generator):
        """n windows drawn uniformly over files (variants), then windows: -> (obs per expert, actions)."""
        files = rng.integers(0, len(self.sets), n)
        obs_parts, act_parts = [], []
        for f in range(len(self.sets)):
            k = int((files == f).sum())
            if k == 0:
                continue
            ids = rng.integers(0, len(self.sets[f][0]), k)
            o, a = self.batch(f, ids, rng)
            obs_parts.append(o)
            act_parts.append(a)
        obs = [{key: torch.cat([p[i][key] for p in obs_parts]) for key in obs_parts[0][i]}
               for i in range(len(obs_parts[0]))]
        return obs, torch.cat(act_parts)


def check_experts(experts: list, dirs: List[str]) -> None:
    c0 = experts[0].cfg
    for e, d in zip(experts[1:], dirs[1:]):
        c = e.cfg
        for key in ("horizon", "n_obs_steps", "n_action_steps", "action_dim"):
            if getattr(c, key) != getattr(c0, key):
                raise SystemExit(f"{d}: {key} {getattr(c, key)} differs from {dirs[0]}'s {getattr(c0, key)}")
        if c.schedule.to_dict() != c0.schedule.to_dict():
            raise SystemExit(f"{d}: schedule differs from {dirs[0]}'s")
        if c.normalization["action"] != c0.normalization["action"]:
            raise SystemExit(f"{d}: action normalization differs from {dirs[0]}'s")


@torch.no_grad()
def expert_outputs(experts: list, obs: list, actions: torch.Tensor, gen: torch.Generator):
    """Features per expert, each expert's eps on a shared (x_t, t), and the true noise."""
    e0 = experts[0]
    x0 = e0.normalize_action(actions)
    noise = torch.randn(x0.shape, generator=gen)
    t = torch.randint(0, e0.cfg.schedule.num_train_timesteps, (x0.shape[0],), generator=gen)
    x_t = e0.schedule.add_noise(x0, noise, t)
    feats, eps = [], []
    for e, o in zip(experts, obs):
        f = e.encode(o)
        feats.append(f)
        eps.append(e.predict(x_t, t, f))
    return feats, torch.stack(eps, dim=1), noise  # eps: [B, E, H, A]


def drop_mask(b: int, n: int, p: float, gen: torch.Generator) -> torch.Tensor:
    mask = (torch.rand(b, n, generator=gen) >= p).to(torch.float32)
    empty = mask.sum(1) == 0
    if empty.any():
        keep = torch.randint(0, n, (int(empty.sum()),), generator=gen)
        mask[empty.nonzero()[:, 0], keep] = 1.0
    return mask


def composed_loss(w: torch.Tensor, eps: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
    mix = (w[:, :, None, None] * eps).sum(1)
    return ((mix - noise) ** 2).mean()


def plot(csv_path: str, png_path: str, names: List[str], evaluation: Optional[dict] = None) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = list(csv.DictReader(open(csv_path)))
    steps = [int(r["step"]) for r in rows]
    fig, axes = plt.subplots(1, 3 if evaluation else 2, figsize=(16 if evaluation else 11, 4))
    a0, a1 = axes[0], axes[1]
    a0.plot(steps, [float(r["loss"]) for r in rows], lw=1, label="gated mix")
    a0.plot(steps, [float(r["uniform_loss"]) for r in rows], lw=1, label="uniform mix")
    a0.set_xlabel("step"); a0.set_ylabel("epsilon MSE of the composed prediction"); a0.set_yscale("log")
    a0.grid(True, alpha=0.3); a0.legend()
    for n in names:
        a1.plot(steps, [float(r[f"w_{n}"]) for r in rows], lw=1, label=n)
    a1.set_xlabel("step"); a1.set_ylabel("mean gate weight (training batch)"); a1.set_ylim(0, 1)
    a1.grid(True, alpha=0.3); a1.legend()
    if evaluation:  # per data file (variant): the mean weights the trained gate gives
        a2 = axes[2]
        files = list(evaluation)
        bottom = np.zeros(len(files))
        for n in names:
            v = np.array([evaluation[f]["mean_weights"][n] for f in files])
            a2.bar(range(len(files)), v, bottom=bottom, label=n)
            bottom += v
        a2.set_xticks(range(len(files)))
        a2.set_xticklabels([os.path.splitext(f)[0] for f in files], rotation=30, ha="right", fontsize=8)
        a2.set_ylabel("mean gate weight (eval windows)"); a2.set_ylim(0, 1); a2.legend(fontsize=8)
    fig.suptitle(os.path.basename(os.path.dirname(os.path.abspath(png_path))))
    fig.tight_layout()
    fig.savefig(png_path, dpi=100)
    plt.close(fig)


@torch.no_grad()
def evaluate(gate: LearnedGate, experts: list, data: Data, names: List[str], n: int, seed: int) -> dict:
    """Per data file (variant): mean gate weights, gated / uniform / single-expert loss on n windows."""
    out = {}
    rng = np.random.default_rng(seed + 11)
    gen = torch.Generator().manual_seed(seed + 11)
    for f, path in enumerate(data.paths):
        ids = rng.integers(0, len(data.sets[f][0]), n)
        obs, actions = data.batch(f, ids, rng)
        feats, eps, noise = expert_outputs(experts, obs, actions, gen)
        mask = torch.ones(n, len(experts))
        w = gate(feats, mask)
        single = {nm: float(((eps[:, i] - noise) ** 2).mean()) for i, nm in enumerate(names)}
        out[os.path.basename(path)] = {
            "mean_weights": {nm: float(w[:, i].mean()) for i, nm in enumerate(names)},
            "gated_loss": float(composed_loss(w, eps, noise)),
            "uniform_loss": float(composed_loss(torch.full_like(w, 1.0 / len(experts)), eps, noise)),
            "single_expert_loss": single}
    return out


def main(argv=None) -> dict:
    a = parse_args(argv)
    torch.set_num_threads(max(1, a.threads))
    dirs = [d for d in a.experts.split(",") if d]
    paths = [p for p in a.data.split(",") if p]
    names = [n for n in a.names.split(",")] if a.names else [os.path.basename(os.path.normpath(d)) for d in dirs]
    if len(names) != len(dirs) or len(set(names)) != len(names):
        raise SystemExit(f"--names: expected {len(dirs)} distinct names, got {names}")
    hidden = [int(h) for h in a.hidden.split(",") if h]
    os.makedirs(a.out, exist_ok=True)
    ckpt_path, log_path = os.path.join(a.out, CHECKPOINT), os.path.join(a.out, LOG)

    seed_everything(a.seed)
    t0 = time.time()
    experts = [load_expert(d) for d in dirs]
    for e in experts:
        for p in e.parameters():
            p.requires_grad_(False)
    check_experts(experts, dirs)
    dims = [e.cond_dim for e in experts]
    data = Data(paths, experts, a.max_demos)
    gate = LearnedGate(dims, hidden, a.temperature)
    opt = torch.optim.AdamW(gate.parameters(), lr=a.lr, weight_decay=a.weight_decay)
    rngs = Rngs(a.seed)
    gen, np_rng = rngs.gen, rngs.np
    step = 0
    resumed = a.resume and os.path.exists(ckpt_path)
    if resumed:
        ck = load_checkpoint(ckpt_path)
        if ck["names"] != names or ck["dims"] != dims or ck["hidden"] != hidden:
            raise SystemExit(f"--resume: {ckpt_path} was trained for other experts or sizes")
        gate.load_state_dict(ck["gate"])
        opt.load_state_dict(ck["optimizer"])
        rngs.restore(ck["rng"])
        step = ck["step"]
    else:
        if a.resume:
            print(f"omnid_train.gate: --resume: no {ckpt_path}, starting afresh", flush=True)
        # Feature statistics for the gate's input normalization, over all files.
        feats = []
        for f in range(len(paths)):
            ids = np_rng.integers(0, len(data.sets[f][0]), a.stats_windows)
            obs, _ = data.batch(f, ids, np_rng)
            with torch.no_grad():
                feats.append(torch.cat([e.encode(o) for e, o in zip(experts, obs)], dim=1))
        allf = torch.cat(feats)
        gate.input_mean.copy_(allf.mean(0))
        gate.input_std.copy_(allf.std(0).clamp_min(1e-3))
    load_s = time.time() - t0
    log = CsvLog(log_path, ["step", "loss", "uniform_loss"] + [f"w_{n}" for n in names] + ["elapsed_s"],
                 step if resumed else None)

    def checkpoint():
        save_checkpoint(ckpt_path, {"step": session.step, "gate": gate.state_dict(), "optimizer": opt.state_dict(),
                                    "rng": rngs.state(), "names": names, "dims": dims, "hidden": hidden})

    session = Session(total=a.steps, start=step, time_limit_min=a.time_limit_min, progress=not a.no_progress,
                      desc="gate")
    win_loss, win_uni, win_w = [], [], []
    gate.train()
    for step in session:
        obs, actions = data.sample(a.batch_size, np_rng)
        feats, eps, noise = expert_outputs(experts, obs, actions, gen)
        mask = drop_mask(actions.shape[0], len(experts), a.drop_prob, gen)
        w = gate(feats, mask)
        loss = composed_loss(w, eps, noise)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        with torch.no_grad():
            uni = composed_loss(mask / mask.sum(1, keepdim=True), eps, noise)
        win_loss.append(loss.item()); win_uni.append(uni.item()); win_w.append(w.detach().mean(0))
        if step % a.log_every == 0 or step == a.steps:
            mw = torch.stack(win_w).mean(0)
            log.row([step, f"{np.mean(win_loss):.6g}", f"{np.mean(win_uni):.6g}"] +
                    [f"{float(v):.4f}" for v in mw] + [f"{session.elapsed():.2f}"])
            win_loss, win_uni, win_w = [], [], []
        session.postfix(loss=f"{loss.item():.4f}", uniform=f"{uni.item():.4f}")
        if step % a.ckpt_every == 0:
            checkpoint()
    step = session.step
    if session.timed_out:
        print(f"omnid_train.gate: --time-limit-min {a.time_limit_min} reached at step {step} of {a.steps}; "
              "exporting; --resume finishes the schedule", flush=True)
    log.close()
    checkpoint()
    gate.eval()
    training = {"steps": step, "seed": a.seed, "batch_size": a.batch_size, "lr": a.lr, "drop_prob": a.drop_prob,
                "data": [os.path.basename(p) for p in paths], "experts": [os.path.basename(os.path.normpath(d)) for d in dirs]}
    extra = [{"modality": e.cfg.modality} for e in experts]
    save_gate(gate, names, a.out, extra, training)
    summary = {"steps": step, "load_s": round(load_s, 2), "train_s_this_run": round(session.elapsed(), 2)}
    if a.eval_windows > 0:
        summary["eval"] = evaluate(gate, experts, data, names, a.eval_windows, a.seed)
    with open(os.path.join(a.out, "eval.json"), "w") as f:
        json.dump(summary, f, indent=2)
    plot(log_path, os.path.join(a.out, "loss.png"), names, summary.get("eval"))
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
