"""Parity fixtures for gate_learned: random gates written by omnid_train.gate's own save_gate, plus
conditions and the weights the PyTorch gate (load_gate) gives them.

    PYTHONPATH=training python3 plugins/gate_learned/tests/make_gate_fixtures.py --out DIR

DIR/<case>/ holds gate.yaml + weights.safetensors and parity.safetensors:
    cond.<i>        F32 [B, cond_dim_i]  expert i's full condition (features, then unrelated values
                                         that the gate must ignore, as dp_native's FiLM part)
    cond_dims       I64 [E]
    weights.<drop>  F32 [B, E]           the reference weights with the experts in <drop> (e.g.
                                         "none", "1", "0_2") passed as NULL
"""
import argparse
import itertools
import os

import torch

from omnid_train.gate import LearnedGate, load_gate, save_gate
from omnid_train.safetensors_format import save_file

NAMES = ["alpha", "beta", "gamma"]
CASES = {
    # name: (feature dims, extra condition values after the features, hidden, temperature)
    "mlp": ([5, 7, 3], [4, 0, 10], [16, 8], 0.7),
    "linear": ([6, 2, 4], [0, 3, 0], [], 1.0),
    "wide": ([128, 384, 64], [1792, 1792, 1792], [64, 64], 1.5),
}


def write_case(out: str, name: str, seed: int, batch: int = 5) -> None:
    dims, extra, hidden, temp = CASES[name]
    g = torch.Generator().manual_seed(seed)
    gate = LearnedGate(dims, hidden, temp)
    with torch.no_grad():
        for p in gate.layers.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * 0.5)
        gate.input_mean.copy_(torch.randn(gate.input_mean.shape, generator=g))
        gate.input_std.copy_(torch.rand(gate.input_std.shape, generator=g) + 0.5)
    d = os.path.join(out, name)
    save_gate(gate, NAMES, d, [{"modality": "state"}] * len(dims))
    ref, names = load_gate(d)  # what the plugin reads, through the exported files
    assert names == NAMES
    conds = [torch.randn(batch, f + x, generator=g) * 2 for f, x in zip(dims, extra)]
    tensors = {f"cond.{i}": c for i, c in enumerate(conds)}
    tensors["cond_dims"] = torch.tensor([c.shape[1] for c in conds], dtype=torch.int64)
    e = len(dims)
    drops = [()] + [c for r in (1, 2) for c in itertools.combinations(range(e), r)]
    with torch.no_grad():
        for drop in drops:
            mask = torch.ones(batch, e)
            for i in drop:
                mask[:, i] = 0
            w = ref([c[:, :f] for c, f in zip(conds, dims)], mask)
            tensors["weights." + ("_".join(map(str, drop)) or "none")] = w
    save_file(tensors, os.path.join(d, "parity.safetensors"), metadata={"format": "omnid-gate-learned-parity/1"})


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    torch.set_num_threads(1)
    for i, name in enumerate(CASES):
        write_case(a.out, name, seed=100 + i)
    print(a.out)


if __name__ == "__main__":
    main()
