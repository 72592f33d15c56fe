"""A BF16 twin of a dp_native expert folder: the same weights, served with `precision: bf16`.

    python3 -m omnid_train.precision --expert config/models/lift_rgb_dit_cm [--out DIR]

writes DIR (default: <expert>_bf16 beside it) holding only an expert.yaml: the source's keys, its
`weights` pointing at the source's file (relative, so the pair moves together) and `precision:
bf16`. dp_native rounds every layer's weights to bfloat16 at load and runs its products on
bfloat16 inputs with float32 sums (docs/training.md, the expert.yaml keys; docs/performance.md,
"BF16 experts").
"""
import argparse
import os
import sys

import yaml


def bf16_twin(expert: str, out: str) -> str:
    src = os.path.join(expert, "expert.yaml")
    with open(src) as f:
        d = yaml.safe_load(f)
    if d.get("plugin") != "dp_native":
        raise SystemExit(f"precision: {src}: plugin is {d.get('plugin')!r}; only dp_native serves bf16")
    if d.get("precision", "fp32") != "fp32":
        raise SystemExit(f"precision: {src} is already precision: {d['precision']}")
    weights = os.path.join(expert, d.get("weights", "weights.safetensors"))
    if not os.path.exists(weights):
        raise SystemExit(f"precision: {weights} does not exist")
    out_d = {}
    for k, v in d.items():  # the source's key order, with precision after weights
        out_d[k] = os.path.relpath(weights, out) if k == "weights" else v
        if k == "weights":
            out_d["precision"] = "bf16"
    if "weights" not in d:
        out_d["weights"], out_d["precision"] = os.path.relpath(weights, out), "bf16"
    os.makedirs(out, exist_ok=True)
    name = os.path.basename(os.path.normpath(expert))
    with open(os.path.join(out, "expert.yaml"), "w") as f:
        f.write(f"# {name} in bfloat16: the same weights, rounded to bf16 at load; every matrix product\n"
                "# runs on bf16 inputs with float32 sums (python3 -m omnid_train.precision; dp_native,\n"
                "# AVX512_BF16). docs/training.md defines every key.\n")
        yaml.safe_dump(out_d, f, sort_keys=False, default_flow_style=None, width=100)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="omnid_train.precision", description=__doc__.splitlines()[0])
    ap.add_argument("--expert", required=True, help="a dp_native expert folder")
    ap.add_argument("--out", default=None, help="the twin's folder (default: <expert>_bf16)")
    a = ap.parse_args(argv)
    out = a.out or os.path.normpath(a.expert) + "_bf16"
    print(bf16_twin(a.expert, out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
