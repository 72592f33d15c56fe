"""python3 -m omnid_train.cells: closed-loop results cells, one omnid-sim rollout JSON per (variant,
column), N episodes on the same seeds (paired across columns), through an omnid-server this starts
on the shipped models and policies (plus any given here) and waits for until it is SERVING.
Resumable: a cell whose JSON exists is kept (delete it to rerun it). Then the table
(python3 -m omnid_train.results_table).

A column is NAME=POLICY[:WEIGHTS]: the cell runs POLICY, with WEIGHTS (a=w,b=w) on every request
when given. Presets build the columns of docs/results.md's tables:

    python3 -m omnid_train.cells results --task lift               # each expert alone, composed, gated
    python3 -m omnid_train.cells results --task stack --sampler ddim:10 --parallel 4
    python3 -m omnid_train.cells bev --task lift                   # lift_bev, composed_bev, gated_bev
    python3 -m omnid_train.cells bev-sweep --task lift --weights 0.25,0.5,0.75
    python3 -m omnid_train.cells bev-views --task lift             # the BEV expert with fewer views
    python3 -m omnid_train.cells mask --task stack --expert stack_mask_pad
    python3 -m omnid_train.cells mask-sweep --task stack --expert stack_mask_pad --partner stack_pc
    python3 -m omnid_train.cells mask-control --task lift --folder runs/train/lift_rgb_ft
    python3 -m omnid_train.cells fewstep --family dit_cm           # the few-step students
    python3 -m omnid_train.cells sampler-steps --task lift --steps 5,10,20,50,100
    python3 -m omnid_train.cells custom --task lift --column a=lift:lift_pc=1 --column b=lift_gated
    python3 -m omnid_train.cells custom --task stack --model runs/train/x --policy-file x.yaml --column x=x

Every preset takes --variants, --episodes (50), --seed (20000), --parallel (2, 4 for stack),
--out, --robot and --server HOST:PORT (use a running server instead of starting one).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import pathlib
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from typing import Dict, List, Optional, Tuple

import yaml

REPO = pathlib.Path(__file__).resolve().parents[2]
SEVEN = ["nominal", "background", "lighting", "camera_shift", "distractors", "object_color", "depth_noise"]
FEWSTEP_VARIANTS = ["nominal", "background", "lighting", "camera_shift", "object_color"]


def build_dir() -> pathlib.Path:
    return pathlib.Path(os.environ.get("OMNID_BUILD_DIR", REPO / "build")).resolve()


class LocalServer:
    """omnid-server on a free loopback port over a server.yaml; started on enter, stopped on exit.
    Waits until the server prints "omnid-server: serving" (after its warm-up)."""

    def __init__(self, config: pathlib.Path, timeout_s: float = 180):
        self.config, self.timeout_s = config, timeout_s
        self.proc: Optional[subprocess.Popen] = None
        self.log: List[str] = []

    def __enter__(self) -> "LocalServer":
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        self.address = f"127.0.0.1:{port}"
        self.proc = subprocess.Popen([str(build_dir() / "bin" / "omnid-server"), "--config", str(self.config),
                                      "--listen", self.address, "--metrics-listen", ""],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        serving = threading.Event()

        def read():
            for line in self.proc.stdout:
                self.log.append(line)
                if "omnid-server: serving" in line:
                    serving.set()

        threading.Thread(target=read, daemon=True).start()
        deadline = time.monotonic() + self.timeout_s
        while not serving.wait(0.1):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.__exit__()
                raise RuntimeError("omnid-server did not start serving:\n" + "".join(self.log[-40:]))
        return self

    def __exit__(self, *exc) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def server_config(tmp: pathlib.Path, models: List[pathlib.Path], policies: List[pathlib.Path]) -> pathlib.Path:
    """A server.yaml over the shipped models and policies plus `models` (expert folders) and
    `policies` (YAML files); state stays in `tmp`."""
    (tmp / "models").mkdir(exist_ok=True)
    (tmp / "policies").mkdir(exist_ok=True)
    for d in sorted((REPO / "config" / "models").iterdir()):
        if d.is_dir():
            os.symlink(d, tmp / "models" / d.name)
    for d in models:
        link = tmp / "models" / d.name
        if link.is_symlink() or link.exists():
            link.unlink()
        os.symlink(d.resolve(), link)
    for f in [*sorted((REPO / "config" / "policies").glob("*.yaml")), *policies]:
        shutil.copy(f, tmp / "policies" / f.name)
    cfg = {"plugin_dirs": [str(build_dir() / "plugins")], "model_repository": str(tmp / "models"),
           "policies": [str(tmp / "policies")], "outcomes_db": str(tmp / "outcomes.sqlite"), "metrics_listen": ""}
    (tmp / "server.yaml").write_text(yaml.safe_dump(cfg))
    return tmp / "server.yaml"


def parse_column(text: str) -> Tuple[str, str, str]:
    """NAME=POLICY[:WEIGHTS] -> (name, policy, weights)."""
    name, eq, rest = text.partition("=")
    policy, _, weights = rest.partition(":")
    if not eq or not name or not policy:
        raise SystemExit(f"cells: --column expects NAME=POLICY[:WEIGHTS], got '{text}'")
    return name, policy, weights


def run_cell(a, address: str, out: pathlib.Path, variant: str, policy: str, weights: str,
             sampler: str = "") -> dict:
    if out.exists():
        return json.loads(out.read_text())
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [str(build_dir() / "bin" / "omnid-sim"), "rollout", "--task", a.task, "--robot", a.robot,
           "--variant", variant, "--episodes", str(a.episodes), "--seed", str(a.seed), "--parallel",
           str(a.parallel), "--quiet", "--server", address, "--policy", policy, "--json", str(out) + ".tmp"]
    if weights:
        cmd += ["--weights", weights]
    if sampler:
        cmd += ["--sampler", sampler]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"cells: omnid-sim failed ({' '.join(cmd)}):\n{p.stderr[-3000:]}")
    os.replace(str(out) + ".tmp", out)
    return json.loads(out.read_text())


def policy_experts(name: str) -> List[str]:
    f = REPO / "config" / "policies" / f"{name}.yaml"
    experts = (yaml.safe_load(f.read_text()) or {}).get("experts", [])
    return [e if isinstance(e, str) else e["name"] for e in experts]


def policy_model(policy: str, expert: str) -> str:
    """The model folder a shipped policy serves `expert` from (its `model:`, else the name)."""
    f = REPO / "config" / "policies" / f"{policy}.yaml"
    for e in (yaml.safe_load(f.read_text()) or {}).get("experts", []):
        if isinstance(e, dict) and e.get("name") == expert:
            return e.get("model", expert)
    return expert


def exists_policy(name: str) -> bool:
    return (REPO / "config" / "policies" / f"{name}.yaml").exists()


def preset(a, tmp: pathlib.Path) -> Tuple[List[Tuple[str, str, str]], List[str], str, List[pathlib.Path], List[pathlib.Path]]:
    """(columns, default variants, default out, extra models, extra policies) of a preset."""
    t, s = a.task, a.seed
    stack_variants = SEVEN + ["mask_noise"]
    if a.preset == "results":
        cols = [(e, t, f"{e}=1") for e in policy_experts(t)] + [("composed", t, "")]
        cols += [("gated", f"{t}_gated", "")] if exists_policy(f"{t}_gated") else []
        return cols, SEVEN, f"runs/results/{t}", [], []
    if a.preset in ("bev", "bev-sweep", "bev-views"):
        bev, partner = f"{t}_bev", {"lift": "lift_rgb", "stack": "stack_mask_pad"}[t]
        variants = SEVEN if t == "lift" else stack_variants
        if a.preset == "bev":
            cols = [(bev, bev, f"{bev}=1"), ("composed_bev", bev, "")]
            cols += [("gated_bev", f"{bev}_gated", "")] if exists_policy(f"{bev}_gated") else []
            return cols, variants, f"docs/results/{bev}/seed{s}", [], []
        if a.preset == "bev-sweep":
            cols = [(f"composed_bev_w{w}", bev, f"{bev}={w},{partner}={round(1 - float(w), 6)}") for w in a.weights]
            return cols, ["nominal", "background", "camera_shift"], f"docs/results/{bev}/seed{s}", [], []
        # The camera ablation: the same weights, fewer views (python3 -m omnid_train.bev_views).
        models, src = [], policy_model(bev, bev)
        for views in ("front", "front,side"):
            d = tmp / "extra" / f"{bev}_{views.replace(',', '_')}"
            subprocess.run([sys.executable, "-m", "omnid_train.bev_views", str(REPO / "config" / "models" / src),
                            str(d), "--cameras", views], check=True, env=dict(os.environ, PYTHONPATH=str(REPO / "training")))
            models.append(d)
        pol = tmp / "extra" / f"{bev}_views.yaml"
        steps = 50 if t == "lift" else 10
        pol.write_text(f"name: {bev}_views\nexperts: [{{name: {bev}, model: {src}}}, {bev}_front_side, {bev}_front]\n"
                       f"weights: {{{bev}: 1.0, {bev}_front_side: 0.0, {bev}_front: 0.0}}\n"
                       f"sampler: {{kind: ddim, steps: {steps}}}\ncomposition: convex\n")
        cols = [(f"{bev}_front", f"{bev}_views", f"{bev}_front=1"),
                (f"{bev}_front_side", f"{bev}_views", f"{bev}_front_side=1")]
        return cols, ["nominal", "background", "camera_shift"], f"docs/results/{bev}_views/seed{s}", models, [pol]
    if a.preset in ("mask", "mask-sweep", "mask-control"):
        m = a.expert or f"{t}_mask"
        out = f"docs/results/{m}/seed{s}"
        if a.preset == "mask":
            cols = [(m, m, f"{m}=1"), ("composed_mask", m, "")]
            cols += [("gated_mask", f"{m}_gated", "")] if exists_policy(f"{m}_gated") else []
            return cols, SEVEN + ["mask_noise"], out, [], []
        if a.preset == "mask-sweep":
            partner = a.partner or f"{t}_pc"
            cols = [(f"composed_mask_w{w}", m, f"{m}={w},{partner}={round(1 - float(w), 6)}") for w in a.weights]
            return cols, ["nominal"], out, [], []
        if not a.folder:
            raise SystemExit("cells: mask-control needs --folder (an expert folder)")
        folder = pathlib.Path(a.folder).resolve()
        pol = tmp / "extra" / "control.yaml"
        pol.write_text(f"name: control\nexperts: [{folder.name}]\n"
                       f"sampler: {{kind: ddim, steps: {50 if t == 'lift' else 10}}}\n")
        return [(folder.name, "control", "")], ["nominal", "distractors"], out, [folder], [pol]
    if a.preset == "fewstep":
        f = a.family
        out = "docs/results/lift_fewstep" + ("" if s == 20000 else f"/seed{s}")
        if f == "dit_cm":
            # The transformer student's EDM teacher alone too (10 Heun steps; not a shipped policy).
            pol = tmp / "extra" / "lift_dit_edm.yaml"
            pol.write_text("name: lift_dit_edm\nexperts: [{name: lift_rgb, model: lift_rgb_dit_edm}]\n"
                           "sampler: {kind: edm, steps: 10, method: heun}\n")
            cols = [("lift_dit_cm_gated", "lift_dit_cm_gated", ""), ("lift_dit_cm", "lift_dit_cm", ""),
                    ("lift_rgb_dit_cm", "lift_dit_cm", "lift_rgb=1"), ("lift_dit_edm", "lift_dit_edm", "")]
            return cols, FEWSTEP_VARIANTS, out, [], [pol]
        cols = [(f"lift_{f}_gated", f"lift_{f}_gated", ""), (f"lift_{f}", f"lift_{f}", ""),
                (f"lift_pc_{f}", f"lift_{f}", "lift_pc=1"), (f"lift_rgb_{f}", f"lift_{f}", "lift_rgb=1")]
        return cols, FEWSTEP_VARIANTS, out, [], []
    if a.preset == "sampler-steps":
        cols = [(e, t, f"{e}=1") for e in policy_experts(t)] + [("composed", t, "")]
        cols += [("gated", f"{t}_gated", "")] if exists_policy(f"{t}_gated") else []
        return cols, ["nominal"], "runs/sampler_steps", [], []
    if a.preset == "custom":
        if not a.column:
            raise SystemExit("cells: custom needs --column NAME=POLICY[:WEIGHTS] (one or more)")
        models = [pathlib.Path(m) for m in a.model or []]
        return [parse_column(c) for c in a.column], SEVEN, f"runs/cells/{t}", models, [pathlib.Path(p) for p in a.policy_file or []]
    raise SystemExit(f"cells: unknown preset {a.preset}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("preset", choices=["results", "bev", "bev-sweep", "bev-views", "mask", "mask-sweep", "mask-control",
                                       "fewstep", "sampler-steps", "custom"])
    ap.add_argument("--task", default="lift", choices=["lift", "stack", "push"])
    ap.add_argument("--robot", default="gripper")
    ap.add_argument("--variants", help="comma-separated (default: the preset's)")
    ap.add_argument("--columns", help="only these of the preset's columns (comma-separated)")
    ap.add_argument("--column", action="append", help="custom: NAME=POLICY[:WEIGHTS] (repeat)")
    ap.add_argument("--model", action="append", help="custom: serve this expert folder too (repeat)")
    ap.add_argument("--policy-file", action="append", help="custom: serve this policy YAML too (repeat)")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, default=20000)
    ap.add_argument("--parallel", type=int, default=0, help="episodes in flight (default 2, stack 4)")
    ap.add_argument("--sampler", default="", help="every cell with this sampler, e.g. ddim:10")
    ap.add_argument("--steps", default="5,10,20,50,100", help="sampler-steps: the DDIM step counts")
    ap.add_argument("--weights", default="0.25,0.5,0.75", help="the sweeps' weights of the expert")
    ap.add_argument("--expert", help="mask presets: the mask expert (default <task>_mask)")
    ap.add_argument("--partner", help="mask-sweep: the other expert (default <task>_pc)")
    ap.add_argument("--folder", help="mask-control: an expert folder to run alone")
    ap.add_argument("--family", default="flow", choices=["cm", "flow", "dit_cm"], help="fewstep: the family")
    ap.add_argument("--out", help="the cells' folder (default: the preset's)")
    ap.add_argument("--server", help="HOST:PORT of a running server (default: start one)")
    ap.add_argument("--no-table", action="store_true", help="do not print the table at the end")
    a = ap.parse_args(argv)
    a.weights = a.weights.split(",")
    a.parallel = a.parallel or (4 if a.task == "stack" else 2)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = pathlib.Path(tmp_name)
        (tmp / "extra").mkdir()
        columns, variants, out, models, policies = preset(a, tmp)
        if a.columns:
            keep = a.columns.split(",")
            unknown = [c for c in keep if c not in [x[0] for x in columns]]
            if unknown:
                raise SystemExit(f"cells: --columns: {', '.join(unknown)} not among {', '.join(x[0] for x in columns)}")
            columns = [c for c in columns if c[0] in keep]
        variants = a.variants.split(",") if a.variants else variants
        out_dir = pathlib.Path(a.out or (REPO / out))
        samplers = [f"ddim:{k}" for k in a.steps.split(",")] if a.preset == "sampler-steps" else [a.sampler]
        with contextlib.ExitStack() as stack:
            cfg = tmp / "cfg"
            cfg.mkdir()
            address = a.server or stack.enter_context(LocalServer(server_config(cfg, models, policies))).address
            total = len(columns) * len(variants) * len(samplers)
            n = 0
            for sampler in samplers:
                base = out_dir / f"ddim{sampler.split(':')[1]}" / a.task if a.preset == "sampler-steps" else out_dir
                for v in variants:
                    for name, policy, weights in columns:
                        n += 1
                        t0 = time.monotonic()
                        path = base / v / f"{name}.json"
                        kept = path.exists()
                        r = run_cell(a, address, path, v, policy, weights, sampler)
                        lo, hi = r["success_rate_wilson95"]
                        print(f"[{n}/{total}] {sampler + ' ' if sampler else ''}{v} {name}: {r['successes']}/{r['episodes']} "
                              f"[{lo:.2f}, {hi:.2f}], {r.get('subgoal', 'subgoal')} {r.get('subgoals', -1)}"
                              + (" (kept)" if kept else f", {time.monotonic() - t0:.0f} s"), flush=True)
    env = dict(os.environ, PYTHONPATH=str(REPO / "training"))
    if a.no_table:
        return 0
    if a.preset == "sampler-steps":
        subprocess.run([sys.executable, "-m", "omnid_train.sampler_steps", str(out_dir), "--task", a.task, "--variant",
                        variants[0], "--png", str(out_dir / f"{a.task}_{variants[0]}.png")], env=env)
    else:
        subprocess.run([sys.executable, "-m", "omnid_train.results_table", str(out_dir)], env=env)
    return 0


if __name__ == "__main__":
    sys.exit(main())
