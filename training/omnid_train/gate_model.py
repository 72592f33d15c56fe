"""The learned gate's network and its file format (gate.yaml + weights.safetensors), apart from
its trainer (omnid_train.gate): plugins/gate_learned implements the same network; docs/gates.md
defines every key."""
import os
from typing import List, Optional, Sequence

import torch
import yaml
from torch import nn

from .safetensors_format import load_file_with_metadata, save_file

FORMAT = "omnid-gate-learned/1"
WEIGHTS = "weights.safetensors"


class LearnedGate(nn.Module):
    """features: list of E tensors [B, d_i] (any values where the mask is 0); mask [B, E] in {0,1}."""

    def __init__(self, feature_dims: Sequence[int], hidden: Sequence[int] = (64, 64),
                 temperature: float = 1.0):
        super().__init__()
        self.feature_dims = [int(d) for d in feature_dims]
        self.hidden = [int(h) for h in hidden]
        self.temperature = float(temperature)
        n = len(self.feature_dims)
        total = sum(self.feature_dims)
        self.register_buffer("input_mean", torch.zeros(total))
        self.register_buffer("input_std", torch.ones(total))
        sizes = [total + n] + self.hidden + [n]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        # Start at the uniform mix: the last layer's output is zero.
        nn.init.zeros_(self.layers[-1].weight)
        nn.init.zeros_(self.layers[-1].bias)

    @property
    def n_experts(self) -> int:
        return len(self.feature_dims)

    def logits(self, features: List[torch.Tensor], mask: torch.Tensor) -> torch.Tensor:
        parts = []
        off = 0
        for i, (f, d) in enumerate(zip(features, self.feature_dims)):
            z = (f - self.input_mean[off:off + d]) / self.input_std[off:off + d]
            parts.append(z * mask[:, i:i + 1])
            off += d
        h = torch.cat(parts + [mask], dim=1)
        for layer in self.layers[:-1]:
            h = torch.relu(layer(h))
        return self.layers[-1](h) / self.temperature

    def forward(self, features: List[torch.Tensor], mask: torch.Tensor) -> torch.Tensor:
        logits = self.logits(features, mask)
        logits = logits.masked_fill(mask <= 0, float("-inf"))
        return torch.softmax(logits, dim=1).nan_to_num(0.0)


def save_gate(gate: LearnedGate, names: Sequence[str], out_dir: str, experts: Optional[Sequence[dict]] = None,
              training: Optional[dict] = None) -> None:
    os.makedirs(out_dir, exist_ok=True)
    tensors = {k: v.detach().to(torch.float32).contiguous() for k, v in gate.state_dict().items()}
    save_file(tensors, os.path.join(out_dir, WEIGHTS), metadata={"format": FORMAT})
    d = {"format": FORMAT, "plugin": "gate_learned", "weights": WEIGHTS,
         "experts": [{"name": str(n), "feature_dim": int(dim)} for n, dim in zip(names, gate.feature_dims)],
         "hidden": list(gate.hidden), "temperature": gate.temperature}
    for e, extra in zip(d["experts"], experts or []):
        e.update({k: v for k, v in extra.items() if k not in e})
    if training:
        d["training"] = training
    tmp = os.path.join(out_dir, "gate.yaml.tmp")
    with open(tmp, "w") as f:
        f.write("# omnid learned gate (plugins/gate_learned); docs/gates.md defines every key.\n")
        yaml.safe_dump(d, f, sort_keys=False, default_flow_style=None, width=100)
    os.replace(tmp, os.path.join(out_dir, "gate.yaml"))


def load_gate(gate_dir: str):
    """-> (LearnedGate in eval mode, expert names)."""
    with open(os.path.join(gate_dir, "gate.yaml")) as f:
        d = yaml.safe_load(f)
    if d.get("plugin") != "gate_learned":
        raise ValueError(f"{gate_dir}: plugin is {d.get('plugin')!r}, not gate_learned")
    names = [e["name"] for e in d["experts"]]
    gate = LearnedGate([e["feature_dim"] for e in d["experts"]], d.get("hidden", []), d.get("temperature", 1.0))
    tensors, _ = load_file_with_metadata(os.path.join(gate_dir, d.get("weights", WEIGHTS)))
    gate.load_state_dict(tensors, strict=True)
    return gate.eval(), names
