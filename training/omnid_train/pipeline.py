"""python3 -m omnid_train.pipeline: reproduces the shipped experts and gates from the manifest
(config/pipeline.yaml): scripted demonstrations from omnid-sim, then the omnid_train runs of each
expert's stages and the gates' training, exported into the models folder. Resumable: rerun after an
interruption and every step continues where it stopped (demos that exist are kept, a run resumes its
checkpoint, a finished expert is only exported again).

    python3 -m omnid_train.pipeline                     # everything the manifest lists
    python3 -m omnid_train.pipeline lift_pc lift_rgb    # only these experts / gates / demos
    python3 -m omnid_train.pipeline --demos-only        # only the demonstrations
    python3 -m omnid_train.pipeline --jobs 2 --time-limit-min 60   # two at a time, 60 min a run
    python3 -m omnid_train.pipeline --runs /tmp/r --models /tmp/m  # elsewhere than runs/, config/models/
    python3 -m omnid_train.pipeline --list              # what the manifest holds and what is done

An expert waits for the experts it starts from (init_from, distill_from, after); --jobs runs that
many experts at once, each with --threads (default: the cores / jobs).
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import hashlib
import os
import pathlib
import shutil
import subprocess
import sys
import threading
import time
from typing import Dict, List, Optional

import yaml

REPO = pathlib.Path(__file__).resolve().parents[2]
GATE_VARIANTS = ["nominal", "background", "lighting", "camera_shift", "distractors", "object_color",
                 "depth_noise", "dead_depth", "dead_rgb"]
EXPORTED = ("expert.yaml", "weights.safetensors", "train_log.csv", "loss.png", "eval.json")


class ManifestError(ValueError):
    pass


@dataclasses.dataclass
class Stage:
    steps: int
    stop_at: Optional[int] = None
    warm: bool = False


@dataclasses.dataclass
class Demos:
    name: str
    task: str
    episodes: int
    seed: int
    robot: str = "gripper"
    camera_size: str = ""
    randomize: str = ""


@dataclasses.dataclass
class Expert:
    name: str
    data: List[str]  # demos names; several are concatenated (episodes of each, in order)
    stages: List[Stage]
    modality: str = ""
    cameras: List[str] = dataclasses.field(default_factory=list)
    objective: str = ""
    init_from: str = ""
    distill_from: str = ""
    freeze_encoder: bool = False
    args: List[str] = dataclasses.field(default_factory=list)
    after: List[str] = dataclasses.field(default_factory=list)
    export_at: int = 0  # ship the run's at_<step>/ export (omnid_train --export-every), not its end


@dataclasses.dataclass
class Gate:
    name: str
    task: str
    experts: List[str]
    policy: str = ""
    demos: int = 10
    steps: int = 500
    robot: str = "gripper"  # omnid-sim's robot for the gate's demos (gripper | arm)


@dataclasses.dataclass
class Manifest:
    demos: Dict[str, Demos]
    experts: Dict[str, Expert]
    gates: Dict[str, Gate]

    def depends(self, name: str) -> List[str]:
        """The manifest's experts that `name` (an expert or a gate) starts from or waits for."""
        if name in self.gates:
            return [e for e in self.gates[name].experts if e in self.experts]
        e = self.experts[name]
        return [d for d in [e.init_from, e.distill_from, *e.after] if d in self.experts]


def _entry(kind, name: str, raw, required=()) -> dict:
    if not isinstance(raw, dict):
        raise ManifestError(f"{kind}.{name}: expected a mapping")
    fields = {f.name for f in dataclasses.fields(kind_types[kind])} - {"name"}
    for k in raw:
        if k not in fields:
            raise ManifestError(f"{kind}.{name}: unknown key '{k}' (known: {', '.join(sorted(fields))})")
    for k in required:
        if k not in raw:
            raise ManifestError(f"{kind}.{name}: missing key '{k}'")
    return dict(raw)


kind_types = {"demos": Demos, "experts": Expert, "gates": Gate}


def _stages(name: str, raw) -> List[Stage]:
    if not isinstance(raw, list) or not raw:
        raise ManifestError(f"experts.{name}.stages: expected a non-empty list")
    out = []
    for i, s in enumerate(raw):
        at = f"experts.{name}.stages[{i}]"
        if not isinstance(s, dict) or not (set(s) <= {"steps", "stop_at", "warm"}):
            raise ManifestError(f"{at}: expected {{steps: N[, stop_at: S]}} or {{warm: N}}")
        if "warm" in s:
            if set(s) != {"warm"}:
                raise ManifestError(f"{at}: a warm stage is {{warm: N}} alone")
            out.append(Stage(int(s["warm"]), warm=True))
        elif "steps" in s:
            out.append(Stage(int(s["steps"]), int(s["stop_at"]) if "stop_at" in s else None))
        else:
            raise ManifestError(f"{at}: needs steps or warm")
        if out[-1].steps <= 0 or (out[-1].stop_at is not None and not 0 < out[-1].stop_at <= out[-1].steps):
            raise ManifestError(f"{at}: steps must be positive and stop_at within them")
    return out


def load_manifest(path: pathlib.Path) -> Manifest:
    raw = yaml.safe_load(pathlib.Path(path).read_text()) or {}
    unknown = set(raw) - set(kind_types)
    if unknown:
        raise ManifestError(f"{path}: unknown section(s) {sorted(unknown)} (demos, experts, gates)")
    demos = {n: Demos(name=n, **_entry("demos", n, d, ("task", "episodes", "seed")))
             for n, d in (raw.get("demos") or {}).items()}
    experts = {}
    for n, d in (raw.get("experts") or {}).items():
        d = _entry("experts", n, d, ("data", "stages"))
        d["stages"] = _stages(n, d["stages"])
        d["args"] = [str(a) for a in d.get("args", [])]
        d["data"] = [d["data"]] if isinstance(d["data"], str) else [str(x) for x in d["data"]]
        for x in d["data"]:
            if x not in demos:
                raise ManifestError(f"experts.{n}.data: '{x}' is not in demos")
        if not d.get("init_from") and not d.get("distill_from") and not d.get("modality"):
            raise ManifestError(f"experts.{n}: a fresh expert needs a modality (or init_from)")
        experts[n] = Expert(name=n, **d)
    gates = {n: Gate(name=n, **_entry("gates", n, g, ("task", "experts"))) for n, g in (raw.get("gates") or {}).items()}
    m = Manifest(demos, experts, gates)
    for n in [*experts, *gates]:
        _check_acyclic(m, n, [])
    return m


def _check_acyclic(m: Manifest, name: str, path: List[str]) -> None:
    if name in path:
        raise ManifestError("a dependency cycle: " + " -> ".join(path + [name]))
    for d in m.depends(name):
        _check_acyclic(m, d, path + [name])


# ---------------------------------------------------------------------------------------------
# Running


@dataclasses.dataclass
class Context:
    runs: pathlib.Path
    models: pathlib.Path
    build: pathlib.Path
    python: str
    threads: int
    time_limit_min: float
    log_lock: threading.Lock = dataclasses.field(default_factory=threading.Lock)

    def say(self, text: str) -> None:
        with self.log_lock:
            print(text, flush=True)

    def run(self, cmd: List[str], **kw) -> int:
        env = dict(os.environ, PYTHONPATH=str(REPO / "training") + os.pathsep + os.environ.get("PYTHONPATH", ""))
        return subprocess.run(cmd, env=env, cwd=REPO, **kw).returncode


def last_step(run: pathlib.Path) -> int:
    log = run / "train_log.csv"
    if not log.exists():
        return 0
    rows = list(csv.DictReader(log.open()))
    return int(rows[-1]["step"]) if rows else 0


def demo_file(ctx: Context, name: str) -> pathlib.Path:
    return ctx.runs / "data" / f"{name}.hdf5"


def make_demos(ctx: Context, d: Demos, parallel: int) -> pathlib.Path:
    out = demo_file(ctx, d.name)
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    ctx.say(f"== demos: {d.name} ({d.episodes} successful {d.task} episodes on the {d.robot}, seed {d.seed})")
    cmd = [str(ctx.build / "bin" / "omnid-sim"), "demos", "--task", d.task, "--robot", d.robot,
           "--episodes", str(d.episodes), "--seed", str(d.seed), "--parallel", str(parallel), "--masks",
           "--out", str(out) + ".tmp"]
    if d.camera_size:
        cmd += ["--camera-size", d.camera_size]
    if d.randomize:
        cmd += ["--randomize", d.randomize]
    if ctx.run(cmd) != 0:
        raise RuntimeError(f"omnid-sim demos for {d.name} failed")
    os.replace(str(out) + ".tmp", out)
    return out


def _source(ctx: Context, name: str) -> str:
    """An init_from / distill_from: another expert's exported folder, or a path."""
    p = pathlib.Path(name)
    return str(p if p.is_absolute() or "/" in name else ctx.models / name)


def stage_commands(ctx: Context, e: Expert):
    """Yields (run folder, target step, trainer arguments) for each stage still to run, in order;
    the caller runs each and stops when one ends short of its target."""
    base = ["--data", ",".join(str(demo_file(ctx, x)) for x in e.data), "--seed", "0", "--threads", str(ctx.threads),
            "--time-limit-min", f"{ctx.time_limit_min:g}"]
    if e.objective:
        base += ["--objective", e.objective]
    if e.freeze_encoder:
        base += ["--freeze-encoder"]
    extra = [a.replace("{models}", str(ctx.models)) for a in e.args]
    own = ["--distill-from", _source(ctx, e.distill_from)] if e.distill_from else []
    if e.init_from:
        own += ["--init-from", _source(ctx, e.init_from)]
    directory = ctx.runs / "train" / e.name
    run = directory
    for s in e.stages:
        if s.warm:
            start, run = run, directory.parent / (e.name + ".warm")
            target = s.steps
            if last_step(run) >= target:
                continue
            args = base + ["--out", str(run), "--steps", str(s.steps)]
            # A warm stage starts from the stage before, not again from the expert's init_from.
            args += ["--resume"] if (run / "checkpoint.pt").exists() else ["--init-from", str(start)]
            distill = ["--distill-from", _source(ctx, e.distill_from)] if e.distill_from else []
            args += distill + extra
        else:
            target = s.stop_at or s.steps
            if last_step(run) >= target:
                continue
            args = base + ["--out", str(run), "--steps", str(s.steps)]
            if run == directory and not e.init_from and not e.distill_from:
                args += ["--modality", e.modality] + (["--cameras", ",".join(e.cameras)] if e.cameras else [])
            if s.stop_at is not None:
                args += ["--stop-at", str(s.stop_at)]
            if (run / "checkpoint.pt").exists():
                args += ["--resume"]
            args += own + extra
        yield run, target, args


def final_run(ctx: Context, e: Expert) -> pathlib.Path:
    d = ctx.runs / "train" / e.name
    return d.parent / (e.name + ".warm") if any(s.warm for s in e.stages) else d


def export(src: pathlib.Path, dest: pathlib.Path, files=EXPORTED) -> bool:
    if not (src / "weights.safetensors").exists():
        return False
    dest.mkdir(parents=True, exist_ok=True)
    for f in files:
        if (src / f).exists():
            shutil.copy2(src / f, dest / f)
    return True


class Lock:
    """A run folder's lock (another pipeline, or a --jobs sibling, may hold it)."""

    def __init__(self, path: pathlib.Path):
        self.path = path

    def __enter__(self):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self.path.mkdir()
        except FileExistsError:
            return False
        return True

    def __exit__(self, *exc):
        try:
            self.path.rmdir()
        except OSError:
            pass


def train_expert(ctx: Context, e: Expert) -> bool:
    """Runs the expert's remaining stages and exports it; True when it is done."""
    directory = ctx.runs / "train" / e.name
    with Lock(directory.parent / (e.name + ".lock")) as held:
        if not held:
            ctx.say(f"== {e.name}: another run holds {directory}.lock, skipped")
            return False
        if (directory / "DONE").exists():
            ctx.say(f"== {e.name}: done")
        else:
            for run, target, args in stage_commands(ctx, e):
                ctx.say(f"== train {e.name}: to step {target} (log {run / 'train_log.csv'})")
                rc = ctx.run(["nice", ctx.python, "-m", "omnid_train", *args])
                # A stage is finished only when its schedule is complete (a time limit
                # checkpoints and stops early; the next run resumes the same stage).
                if rc != 0 or last_step(run) < target:
                    ctx.say(f"== {e.name}: stopped before step {target}; rerun to resume")
                    break
            else:
                directory.mkdir(parents=True, exist_ok=True)
                (directory / "DONE").touch()
        if export_expert(ctx, e):
            ctx.say(f"== {e.name}: in {ctx.models / e.name}" + (f" (its step {e.export_at})" if e.export_at else ""))
        return (directory / "DONE").exists()


def export_expert(ctx: Context, e: Expert) -> bool:
    """The finished run's expert into the models folder; with export_at, the weights and
    expert.yaml of its at_<step>/ export, beside the whole run's log and loss curve."""
    run = final_run(ctx, e)
    if not e.export_at:
        return export(run, ctx.models / e.name)
    at = run / f"at_{e.export_at}"
    if not (run / "weights.safetensors").exists() or not (at / "weights.safetensors").exists():
        return False
    export(run, ctx.models / e.name, ("train_log.csv", "loss.png"))
    return export(at, ctx.models / e.name, ("expert.yaml", "weights.safetensors"))


def gate_names(ctx: Context, g: Gate) -> List[str]:
    """The names the gate's policy gives its expert folders (else the folder names)."""
    by_model = {}
    policy = REPO / "config" / "policies" / f"{g.policy or g.task}.yaml"
    if policy.exists():
        for e in (yaml.safe_load(policy.read_text()) or {}).get("experts", []):
            name, model = (e, e) if isinstance(e, str) else (e["name"], e.get("model", e["name"]))
            by_model[model] = name
    return [by_model.get(x, x) for x in g.experts]


def train_gate(ctx: Context, g: Gate, parallel: int) -> bool:
    dirs = [ctx.models / x for x in g.experts]
    missing = [str(d) for d in dirs if not (d / "weights.safetensors").exists()]
    if missing:
        ctx.say(f"== {g.name}: its experts are not trained yet ({', '.join(missing)})")
        return False
    names = gate_names(ctx, g)
    variants = list(GATE_VARIANTS)
    if any("mask_labels: " in (d / "expert.yaml").read_text() and "mask_labels: 0" not in (d / "expert.yaml").read_text()
           for d in dirs):
        variants.append("mask_noise")  # a gate over a mask expert also sees the detector failing
    data = []
    for i, v in enumerate(variants):  # seeds 3000, 3100, ...: disjoint from the experts' 1000
        prefix = "" if g.robot == "gripper" else f"{g.robot}_"
        out = ctx.runs / "data" / f"{prefix}{g.task}_gate_{v}_{g.demos}.hdf5"
        if not out.exists():
            ctx.say(f"== demos: {prefix}{g.task}, variant {v} ({g.demos} successful episodes, seed {3000 + 100 * i})")
            cmd = [str(ctx.build / "bin" / "omnid-sim"), "demos", "--task", g.task, "--robot", g.robot, "--variant", v,
                   "--episodes", str(g.demos), "--seed", str(3000 + 100 * i), "--parallel", str(parallel), "--masks",
                   "--out", str(out) + ".tmp"]
            if ctx.run(cmd) != 0:
                raise RuntimeError(f"omnid-sim demos for {g.name} ({v}) failed")
            os.replace(str(out) + ".tmp", out)
        data.append(str(out))
    run = ctx.runs / "train" / g.name
    # What the gate was trained from: the experts' weights and the schedule. A change restarts it.
    h = hashlib.sha256()
    for d in dirs:
        h.update(str(d).encode() + hashlib.sha256((d / "weights.safetensors").read_bytes()).digest())
    h.update(f"names={','.join(names)} steps={g.steps} demos={g.demos} {' '.join(variants)}".encode())
    stamp = h.hexdigest()
    if (run / "STAMP").exists() and (run / "STAMP").read_text().strip() != stamp:
        ctx.say(f"== {g.name}: the experts or the schedule changed since {run} was trained; starting afresh")
        shutil.rmtree(run)
    run.mkdir(parents=True, exist_ok=True)
    (run / "STAMP").write_text(stamp + "\n")
    if (run / "DONE").exists():
        ctx.say(f"== {g.name}: done")
    else:
        args = ["--experts", ",".join(map(str, dirs)), "--names", ",".join(names), "--data", ",".join(data),
                "--out", str(run), "--steps", str(g.steps), "--seed", "0", "--threads", str(ctx.threads),
                "--time-limit-min", f"{ctx.time_limit_min:g}", "--ckpt-every", "50"]
        if (run / "checkpoint.pt").exists():
            args.append("--resume")
        ctx.say(f"== train {g.name}: {g.steps} steps (log {run / 'train_log.csv'})")
        ctx.run(["nice", ctx.python, "-m", "omnid_train.gate", *args])
        if last_step(run) >= g.steps:
            (run / "DONE").touch()
    if (run / "DONE").exists() and (run / "gate.yaml").exists():
        export(run, ctx.models / g.name, ("gate.yaml", "weights.safetensors", "train_log.csv", "loss.png", "eval.json"))
        ctx.say(f"== {g.name}: exported to {ctx.models / g.name} (a policy uses it with 'gate: {g.name}')")
        return True
    return False


def schedule(m: Manifest, names: List[str], jobs: int, work) -> Dict[str, bool]:
    """Runs work(name) for every name, at most `jobs` at once, each after the names it depends on
    (that are in `names`) finished. A name whose dependency did not finish is skipped."""
    done: Dict[str, bool] = {}
    running: Dict[str, threading.Thread] = {}
    results: Dict[str, bool] = {}
    pending = list(names)
    while pending or running:
        for n, t in list(running.items()):
            if not t.is_alive():
                done[n] = results.get(n, False)
                del running[n]
        for n in list(pending):
            deps = [d for d in m.depends(n) if d in names]
            if any(d in done and not done[d] for d in deps):
                pending.remove(n)
                done[n] = False
                print(f"== {n}: skipped, {', '.join(d for d in deps if not done.get(d))} did not finish", flush=True)
                continue
            if len(running) >= jobs or not all(done.get(d) for d in deps):
                continue
            pending.remove(n)

            def target(n=n):
                try:
                    results[n] = bool(work(n))
                except Exception as err:  # one expert's failure stops only what depends on it
                    print(f"== {n}: {err}", flush=True)
                    results[n] = False

            running[n] = threading.Thread(target=target, name=n)
            running[n].start()
        time.sleep(0.05)
    return done


def status(ctx: Context, m: Manifest) -> None:
    for n, d in m.demos.items():
        print(f"demos   {n:22s} {'present' if demo_file(ctx, n).exists() else 'missing'}")
    for n, e in m.experts.items():
        run = ctx.runs / "train" / n
        state = "done" if (run / "DONE").exists() else f"step {last_step(final_run(ctx, e))}"
        total = sum(s.steps for s in e.stages)
        shipped = "shipped" if (ctx.models / n / "weights.safetensors").exists() else "not shipped"
        print(f"expert  {n:22s} {state:12s} ({len(e.stages)} stage(s), {total} steps in all) {shipped}")
    for n, g in m.gates.items():
        run = ctx.runs / "train" / n
        state = "done" if (run / "DONE").exists() else f"step {last_step(run)}"
        print(f"gate    {n:22s} {state:12s} over {', '.join(g.experts)}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("names", nargs="*", help="experts, gates or demos of the manifest (default: all)")
    ap.add_argument("--manifest", default=str(REPO / "config" / "pipeline.yaml"))
    ap.add_argument("--demos-only", action="store_true", help="only the demonstrations")
    ap.add_argument("--list", action="store_true", help="what the manifest holds and how far each is")
    ap.add_argument("--jobs", type=int, default=1, help="experts trained at once (default 1)")
    ap.add_argument("--threads", type=int, default=0, help="threads per run (default: cores / jobs)")
    ap.add_argument("--time-limit-min", type=float, default=90,
                    help="a run checkpoints, exports and stops after this; rerun to go on (default 90)")
    ap.add_argument("--runs", default=str(REPO / "runs"))
    ap.add_argument("--models", default=str(REPO / "config" / "models"))
    ap.add_argument("--build", default=os.environ.get("OMNID_BUILD_DIR", str(REPO / "build")))
    ap.add_argument("--python", default=sys.executable, help="the interpreter of the omnid_train runs")
    a = ap.parse_args(argv)
    try:
        m = load_manifest(pathlib.Path(a.manifest))
    except (ManifestError, OSError, yaml.YAMLError) as err:
        print(f"pipeline: {err}", file=sys.stderr)
        return 2
    if a.jobs < 1:
        print("pipeline: --jobs must be >= 1", file=sys.stderr)
        return 2
    cores = os.cpu_count() or 1
    ctx = Context(pathlib.Path(a.runs).resolve(), pathlib.Path(a.models).resolve(), pathlib.Path(a.build).resolve(),
                  a.python, a.threads or max(1, cores // a.jobs), a.time_limit_min)
    if a.list:
        status(ctx, m)
        return 0
    known = set(m.demos) | set(m.experts) | set(m.gates)
    unknown = [n for n in a.names if n not in known]
    if unknown:
        print(f"pipeline: not in {a.manifest}: {', '.join(unknown)}", file=sys.stderr)
        return 2
    wanted = a.names or [*m.experts, *m.gates]
    experts = [n for n in wanted if n in m.experts]
    gates = [n for n in wanted if n in m.gates]
    # The demos the wanted experts read (or the named demos, or all with --demos-only).
    demos = [n for n in wanted if n in m.demos]
    demos += [x for n in experts for x in m.experts[n].data if x not in demos]
    if a.demos_only:
        demos = [n for n in wanted if n in m.demos] or list(m.demos)
    for n in demos:
        make_demos(ctx, m.demos[n], cores)
    if a.demos_only:
        return 0
    done = schedule(m, experts + gates, a.jobs,
                    lambda n: train_expert(ctx, m.experts[n]) if n in m.experts else train_gate(ctx, m.gates[n], cores))
    unfinished = [n for n, ok in done.items() if not ok]
    if unfinished:
        print(f"pipeline: not finished: {', '.join(unfinished)} (rerun to resume)", flush=True)
    return 0 if not unfinished else 1


if __name__ == "__main__":
    sys.exit(main())
