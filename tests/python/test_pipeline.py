"""python3 -m omnid_train.pipeline over config/pipeline.yaml: the omnid_train runs each expert's
stages start ({steps}, {steps, stop_at}, a second {steps} resuming on a new schedule, {warm}), in
order, when they resume, what is copied into the models folder, the order of dependent experts with
--jobs, and the manifest's refusals. omnid_train is replaced by a stand-in interpreter (--python)
that records its arguments and writes what a run writes, so the pipeline's bookkeeping is tested
without training anything."""
import json
import os
import stat
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# Records argv, then behaves like omnid_train: train_log.csv up to --stop-at / --steps (or only
# to FAKE_STOP_EARLY, as a time limit would), a checkpoint, an exported expert.
FAKE = r'''#!/usr/bin/python3
import json, os, sys
args = sys.argv[3:]  # "-m omnid_train ..."
import time
t0 = time.time(); time.sleep(float(os.environ.get("FAKE_SLEEP", "0")))
with open(os.environ["FAKE_CALLS"] + ".spans", "a") as f:
    f.write("%f %f\n" % (t0, time.time()))
with open(os.environ["FAKE_CALLS"], "a") as f:
    f.write(json.dumps(args) + "\n")
def val(k):
    return args[args.index(k) + 1] if k in args else None
out, steps, stop = val("--out"), int(val("--steps")), val("--stop-at")
target = min(steps, int(stop)) if stop else steps
early = os.environ.get("FAKE_STOP_EARLY")
if early:
    target = min(target, int(early))
os.makedirs(out, exist_ok=True)
with open(os.path.join(out, "train_log.csv"), "w") as f:
    f.write("step,loss,lr,ema_decay,elapsed_s\n%d,0.1,0,0.9,1\n" % target)
for name in ("checkpoint.pt", "weights.safetensors", "loss.png"):
    open(os.path.join(out, name), "w").write(out)
open(os.path.join(out, "expert.yaml"), "w").write("from: %s\n" % out)
every = int(val("--export-every") or 0)
for k in range(every, target, every) if every else ():
    at = os.path.join(out, "at_%d" % k)
    os.makedirs(at, exist_ok=True)
    for name in ("weights.safetensors", "expert.yaml"):
        open(os.path.join(at, name), "w").write("from: %s\n" % at)
'''


@pytest.fixture
def env(tmp_path):
    runs, models, build = tmp_path / "runs", tmp_path / "models", tmp_path / "build"
    (runs / "data").mkdir(parents=True)
    for task in ("lift", "stack", "stack_rand"):
        (runs / "data" / f"{task}.hdf5").write_text("")
    (build / "bin").mkdir(parents=True)
    sim = build / "bin" / "omnid-sim"
    sim.write_text("#!/bin/sh\nexit 1\n")
    fake = tmp_path / "fake_python"
    fake.write_text(FAKE)
    for f in (sim, fake):
        f.chmod(f.stat().st_mode | stat.S_IEXEC)
    e = dict(os.environ, FAKE_CALLS=str(tmp_path / "calls.jsonl"),
             PIPELINE_ARGS=json.dumps(["--runs", str(runs), "--models", str(models), "--build", str(build),
                                       "--python", str(fake)]))
    e.pop("FAKE_STOP_EARLY", None)
    return e, runs, models, tmp_path / "calls.jsonl"


def pipeline(env, *args, **extra):
    e = dict(env, **extra)
    cmd = [sys.executable, "-m", "omnid_train.pipeline", *json.loads(e["PIPELINE_ARGS"]), *args]
    return subprocess.run(cmd, env=dict(e, PYTHONPATH=os.path.join(ROOT, "training")), cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def run(env, *experts, **extra):
    p = pipeline(env, *experts, **extra)
    assert p.returncode in (0, 1), p.stdout + p.stderr
    return p.stdout


def calls(path):
    if not path.exists():
        return []
    out = [json.loads(line) for line in path.read_text().splitlines()]
    path.unlink()
    return out


def flag(args, k):
    return args[args.index(k) + 1] if k in args else None


def test_stop_at_then_warm_restart_then_its_resume(env):
    e, runs, models, log = env
    run(e, "lift_bev")   # {steps: 3000, stop_at: 1077}, {warm: 1800}, {steps: 3300}
    c = calls(log)
    assert len(c) == 3
    first, warm, longer = c
    assert flag(first, "--out") == str(runs / "train" / "lift_bev")
    assert (flag(first, "--steps"), flag(first, "--stop-at")) == ("3000", "1077")
    assert "--resume" not in first and flag(first, "--modality") == "bev"
    assert flag(first, "--cameras") == "front,side,wrist"
    assert flag(warm, "--out") == str(runs / "train" / "lift_bev.warm")
    assert flag(warm, "--steps") == "1800" and flag(warm, "--init-from") == str(runs / "train" / "lift_bev")
    assert "--modality" not in warm and "--resume" not in warm
    # The stage after the warm restart resumes the warm run on the longer schedule.
    assert flag(longer, "--out") == str(runs / "train" / "lift_bev.warm")
    assert flag(longer, "--steps") == "3300" and "--resume" in longer
    assert "--init-from" not in longer and "--modality" not in longer
    # What ships is the warm run's export.
    assert (models / "lift_bev" / "expert.yaml").read_text() == "from: %s\n" % (runs / "train" / "lift_bev.warm")
    # Done: a rerun trains nothing.
    assert "done" in run(e, "lift_bev")
    assert calls(log) == []


def test_interrupted_stages_resume(env):
    e, runs, models, log = env
    run(e, "lift_bev", FAKE_STOP_EARLY="500")   # a time limit at step 500 of the first stage
    c = calls(log)
    assert len(c) == 1 and flag(c[0], "--stop-at") == "1077"
    assert not (models / "lift_bev").exists()  # nothing of the warm run to ship yet
    run(e, "lift_bev", FAKE_STOP_EARLY="1000")  # resumes stage 1, stops again
    c = calls(log)
    assert len(c) == 1 and "--resume" in c[0] and flag(c[0], "--stop-at") == "1077"
    run(e, "lift_bev", FAKE_STOP_EARLY="2500")  # stage 1 done, the warm run, then its resume stops at 2500
    c = calls(log)
    assert [flag(x, "--out") for x in c] == [str(runs / "train" / "lift_bev")] + [str(runs / "train" / "lift_bev.warm")] * 2
    assert "--resume" in c[0] and flag(c[1], "--init-from") == str(runs / "train" / "lift_bev")
    assert flag(c[2], "--steps") == "3300"
    run(e, "lift_bev")                           # only the last stage is left
    c = calls(log)
    assert len(c) == 1 and flag(c[0], "--steps") == "3300" and "--resume" in c[0]
    run(e, "lift_bev", FAKE_STOP_EARLY="0")      # nothing left to do
    assert calls(log) == []


def test_warm_restart_resumes_its_own_checkpoint(env):
    e, runs, models, log = env
    run(e, "lift_bev", FAKE_STOP_EARLY="1077")
    c = calls(log)
    assert len(c) == 2 and flag(c[1], "--init-from")  # the warm run stopped at 1077 of 1800
    run(e, "lift_bev")
    c = calls(log)
    assert [flag(x, "--out") for x in c] == [str(runs / "train" / "lift_bev.warm")] * 2
    assert "--resume" in c[0] and "--init-from" not in c[0] and flag(c[0], "--steps") == "1800"


def test_resume_on_a_new_schedule(env):
    e, runs, models, log = env
    run(e, "lift_rgb")
    c = calls(log)
    assert [(flag(x, "--steps"), "--resume" in x) for x in c] == [("2000", False), ("5000", True)]
    assert all(flag(x, "--stop-at") is None for x in c)
    assert (models / "lift_rgb" / "expert.yaml").read_text() == "from: %s\n" % (runs / "train" / "lift_rgb")


def test_a_rows_own_arguments_reach_every_run(env):
    e, runs, models, log = env
    run(e, "stack_mask")   # init_from stack_rgb, --mask-labels 2, {steps: 3500}
    c = calls(log)
    assert len(c) == 1
    assert flag(c[0], "--init-from") == str(models / "stack_rgb")  # {models} is the models folder
    assert flag(c[0], "--mask-labels") == "2" and flag(c[0], "--steps") == "3500"
    # The warm start takes modality and cameras from the expert it starts from.
    assert "--modality" not in c[0] and "--cameras" not in c[0]
    run(e, "stack_rgb")    # {steps: 2000}, {steps: 6000}, --max-demos 200: both stages read 200 demos
    c = calls(log)
    assert [flag(x, "--max-demos") for x in c] == ["200", "200"]
    assert flag(c[0], "--modality") == "rgb"


def test_an_expert_on_several_demo_sets_reads_them_all(env):
    e, runs, models, log = env
    run(e, "stack_mask_mixed_drop")   # data: [stack, stack_rand]; stages to 3000, 5000, 9000, 12000
    c = calls(log)
    assert [flag(x, "--steps") for x in c] == ["3000", "5000", "9000", "12000"]
    for x in c:  # every stage reads both sets
        assert flag(x, "--data") == f"{runs / 'data' / 'stack.hdf5'},{runs / 'data' / 'stack_rand.hdf5'}"
        assert flag(x, "--rgb-dropout") == "0.3"
    assert flag(c[0], "--init-from") == str(models / "stack_mask_pad")


def test_stack_bev_warm_starts_from_lift_bev_with_its_ranges_refit(env):
    e, runs, models, log = env
    # init_from lift_bev, --refit-normalization --pad-after 15 --action-normalization-from
    # {models}/stack_mask_pad, {steps: 1500}, {warm: 300}
    run(e, "stack_bev")
    c = calls(log)
    assert [flag(x, "--steps") for x in c] == ["1500", "300"]
    assert all(flag(x, "--data") == str(runs / "data" / "stack.hdf5") for x in c)
    assert flag(c[0], "--init-from") == str(models / "lift_bev") and "--modality" not in c[0]
    # The warm stage starts from the first stage, not again from the row's --init-from.
    assert flag(c[1], "--init-from") == str(runs / "train" / "stack_bev")
    assert c[1].count("--init-from") == 1 and flag(c[1], "--out") == str(runs / "train" / "stack_bev.warm")
    for x in c:
        assert "--refit-normalization" in x and flag(x, "--pad-after") == "15"
        assert flag(x, "--action-normalization-from") == str(models / "stack_mask_pad")
    assert (models / "stack_bev" / "expert.yaml").read_text() == "from: %s\n" % (runs / "train" / "stack_bev.warm")


def test_a_consistency_student_distills_from_its_teachers_export_and_waits_for_it(env):
    e, runs, models, log = env
    out = run(e, "lift_rgb_dit_edm", "lift_rgb_dit_cm", "--jobs", "2", FAKE_SLEEP="0.5")
    c = calls(log)
    assert [flag(x, "--out") for x in c] == [str(runs / "train" / n) for n in ("lift_rgb_dit_edm", "lift_rgb_dit_cm")]
    teacher, student = c
    assert flag(teacher, "--objective") == "edm" and flag(teacher, "--init-from") == str(models / "lift_rgb")
    assert "--freeze-encoder" in teacher and flag(teacher, "--backbone") == "transformer"
    assert flag(student, "--objective") == "consistency"
    assert flag(student, "--distill-from") == str(models / "lift_rgb_dit_edm")
    assert "--init-from" not in student and "--modality" not in student
    assert (models / "lift_rgb_dit_cm" / "expert.yaml").exists(), out


def test_an_unfinished_teacher_holds_back_its_student(env):
    e, runs, models, log = env
    p = pipeline(e, "lift_pc_edm", "lift_pc_cm", FAKE_STOP_EARLY="100")
    assert p.returncode == 1 and "not finished: lift_pc_edm, lift_pc_cm" in p.stdout, p.stdout
    assert [flag(x, "--out") for x in calls(log)] == [str(runs / "train" / "lift_pc_edm")]


def test_independent_experts_run_side_by_side_with_jobs_and_one_by_one_without(env):
    e, runs, models, log = env
    spans = lambda: [tuple(map(float, l.split())) for l in open(str(log) + ".spans").read().splitlines()]  # noqa: E731
    run(e, "lift_state", "lift_pc", "--jobs", "2", FAKE_SLEEP="1")
    (a0, a1), (b0, b1) = spans()
    assert a0 < b1 and b0 < a1  # the two runs overlapped
    assert len(calls(log)) == 2
    os.unlink(str(log) + ".spans")
    run(e, "stack_state", "lift_mask", FAKE_SLEEP="0.2")
    (a0, a1), (b0, b1) = spans()
    assert a1 <= b0  # one at a time


@pytest.mark.parametrize("text, message", [
    ("experts: {x: {data: lift, stages: [{steps: 10}]}}\ndemos: {lift: {task: lift, episodes: 1, seed: 0}}",
     "a fresh expert needs a modality"),
    ("experts: {x: {data: nowhere, modality: state, stages: [{steps: 10}]}}", "'nowhere' is not in demos"),
    ("experts: {x: {data: [lift, nowhere], modality: state, stages: [{steps: 10}]}}\n"
     "demos: {lift: {task: lift, episodes: 1, seed: 0}}", "'nowhere' is not in demos"),
    ("demos: {lift: {task: lift, episodes: 1, seed: 0, colour: red}}", "unknown key 'colour'"),
    ("experts: {x: {data: lift, modality: state, stages: [{steps: 10, stop_at: 20}]}}\n"
     "demos: {lift: {task: lift, episodes: 1, seed: 0}}", "stop_at within them"),
    ("experts: {a: {data: d, init_from: b, stages: [{steps: 1}]}, b: {data: d, init_from: a, stages: [{steps: 1}]}}\n"
     "demos: {d: {task: lift, episodes: 1, seed: 0}}", "a dependency cycle"),
])
def test_a_bad_manifest_is_refused_naming_the_entry(env, tmp_path, text, message):
    e, runs, models, log = env
    m = tmp_path / "manifest.yaml"
    m.write_text(text + "\n")
    p = pipeline(e, "--manifest", str(m))
    assert p.returncode == 2 and message in p.stderr, p.stderr
    assert calls(log) == []


def test_export_at_ships_that_step_of_the_run_with_the_whole_runs_log(env, tmp_path):
    e, runs, models, log = env
    m = tmp_path / "manifest.yaml"
    m.write_text("demos: {lift: {task: lift, episodes: 1, seed: 1}}\n"
                 "experts:\n  x: {data: lift, modality: bev, export_at: 2000,"
                 " args: [--export-every, 1000], stages: [{steps: 4000}]}\n")
    p = pipeline(e, "--manifest", str(m), "x")
    assert p.returncode == 0, p.stdout + p.stderr
    assert "its step 2000" in p.stdout
    assert (models / "x" / "expert.yaml").read_text() == "from: %s\n" % (runs / "train" / "x" / "at_2000")
    assert (models / "x" / "weights.safetensors").read_text() == "from: %s\n" % (runs / "train" / "x" / "at_2000")
    assert (models / "x" / "train_log.csv").read_text().splitlines()[-1].startswith("4000,")


def test_the_shipped_manifest_lists_every_shipped_expert_and_gate():
    sys.path.insert(0, os.path.join(ROOT, "training"))
    from omnid_train.pipeline import load_manifest
    m = load_manifest(os.path.join(ROOT, "config", "pipeline.yaml"))
    shipped = sorted(d for d in os.listdir(os.path.join(ROOT, "config", "models"))
                     if os.path.exists(os.path.join(ROOT, "config", "models", d, "train_log.csv")))
    missing = [d for d in shipped if d not in m.experts and d not in m.gates]
    assert missing == []
