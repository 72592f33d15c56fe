"""Training objectives per family, and the warm start from an existing expert.

    ddpm, edm, flow  DiffusionPolicy.loss (policy.py).
    consistency      consistency distillation (Song et al. 2023, as Consistency Policy trains it):
                     a student f_theta warm-started from an EDM teacher, a target network f_theta-
                     that follows the student as an EMA (decay --target-ema), N Karras bins.
                     Per sample: n ~ U{0 .. N-2}, x_{n+1} = x0 + sigma_{n+1} z, one Heun step of
                     the teacher's probability-flow ODE to sigma_n gives x_n, and the loss is
                     d(f_theta(x_{n+1}, sigma_{n+1}), f_theta-(x_n, sigma_n)) with d = MSE
                     (or pseudo-Huber).

With a frozen encoder (--freeze-encoder) the condition is computed once per batch without
gradients and shared by student, target and teacher (they hold the same encoder weights).
"""
import copy
import torch

from .config import ExpertConfig
from .families import karras_sigmas, pseudo_huber


def warm_start_config(expert_dir: str, a) -> ExpertConfig:
    """The configuration of the expert in expert_dir (modality, cameras, sizes, normalization),
    which a warm-started run keeps so that its weights load and its inputs mean the same."""
    import os

    import yaml
    with open(os.path.join(expert_dir, "expert.yaml")) as f:
        cfg = ExpertConfig.from_dict(yaml.safe_load(f))
    if a.modality is not None and a.modality != cfg.modality:
        raise SystemExit(f"--modality {a.modality}: {expert_dir} is a {cfg.modality} expert")
    return cfg


class Objective:
    """loss = objective(obs, actions, generator); after_step() once per optimizer step."""

    def __init__(self, model, freeze_encoder: bool):
        self.model = model
        self.freeze_encoder = freeze_encoder

    def condition(self, obs, generator):
        if self.freeze_encoder:
            with torch.no_grad():
                return self.model.encode(obs, generator)
        return self.model.encode(obs, generator)

    def __call__(self, obs, actions, generator=None):
        return self.model.loss(obs, actions, generator, cond=self.condition(obs, generator))

    def after_step(self):
        pass

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, d: dict) -> None:
        pass


class ConsistencyDistillation(Objective):
    def __init__(self, model, teacher, bins: int, target_ema: float, loss: str, freeze_encoder: bool):
        super().__init__(model, freeze_encoder)
        f = model.cfg.family
        if teacher.cfg.family.family != "edm":
            raise SystemExit(f"--distill-from: the teacher is a {teacher.cfg.family.family} expert; "
                             "consistency distillation needs an edm teacher")
        for k in ("sigma_min", "sigma_max", "sigma_data"):
            if abs(getattr(teacher.cfg.family, k) - getattr(f, k)) > 1e-9:
                raise SystemExit(f"--distill-from: teacher {k} {getattr(teacher.cfg.family, k)} differs "
                                 f"from the student's {getattr(f, k)}")
        if bins < 2:
            raise SystemExit("--bins must be at least 2")
        self.teacher = teacher.eval().requires_grad_(False)
        self.target = copy.deepcopy(model).requires_grad_(False)
        self.target.train(model.training)
        # Ascending: sigmas[0] = sigma_min ... sigmas[N-1] = sigma_max.
        self.sigmas = karras_sigmas(bins, f.sigma_min, f.sigma_max, f.rho).flip(0).to(torch.float32)
        self.mu = target_ema
        self.loss_kind = loss
        self.shared_cond = freeze_encoder and _same_encoder(model, teacher)

    def __call__(self, obs, actions, generator=None):
        m = self.model
        x0 = m.normalize_action(actions)
        b = x0.shape[0]
        n = torch.randint(0, len(self.sigmas) - 1, (b,), generator=generator)
        s_hi, s_lo = self.sigmas[n + 1], self.sigmas[n]
        z = torch.randn(x0.shape, generator=generator)
        shape = (-1, 1, 1)
        x_hi = x0 + s_hi.reshape(shape) * z
        cond = self.condition(obs, generator)
        with torch.no_grad():
            t_cond = cond if self.shared_cond else self.teacher.encode(obs, generator)
            x_lo = heun_step(self.teacher, x_hi, s_hi, s_lo, t_cond)
            tgt_cond = cond if self.shared_cond else self.target.encode(obs, generator)
            target = self.target.predict_level(x_lo, s_lo, tgt_cond)
        pred = m.predict_level(x_hi, s_hi, cond)
        if self.loss_kind == "pseudo_huber":
            return pseudo_huber(pred, target)
        return torch.nn.functional.mse_loss(pred, target)

    @torch.no_grad()
    def after_step(self):
        for p, t in zip(self.model.parameters(), self.target.parameters()):
            t.mul_(self.mu).add_(p.detach(), alpha=1 - self.mu)

    def state_dict(self) -> dict:
        return {"target": self.target.state_dict()}

    def load_state_dict(self, d: dict) -> None:
        if "target" in d:
            self.target.load_state_dict(d["target"])


def _same_encoder(a, b) -> bool:
    sa, sb = a.obs_encoder.state_dict(), b.obs_encoder.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def heun_step(teacher, x, s_from, s_to, cond):
    """One Heun step of dx/dsigma = (x - D(x, sigma)) / sigma from s_from to s_to (per row)."""
    shape = (-1, 1, 1)
    d1 = (x - teacher.predict_level(x, s_from, cond)) / s_from.reshape(shape)
    h = (s_to - s_from).reshape(shape)
    x_e = x + h * d1
    d2 = (x_e - teacher.predict_level(x_e, s_to, cond)) / s_to.reshape(shape)
    return x + h * 0.5 * (d1 + d2)


def make_objective(model, a) -> Objective:
    if model.cfg.family.family != "consistency":
        return Objective(model, a.freeze_encoder)
    from .export import load_expert
    teacher = load_expert(a.distill_from)
    return ConsistencyDistillation(model, teacher, a.bins, a.target_ema, a.cm_loss, a.freeze_encoder)
