#!/usr/bin/env bash
# Reproduces every shipped expert from scratch, with fixed seeds: scripted demonstrations from
# omnid-sim, then one omnid_train run per expert, exported into config/models/<expert>/.
# Resumable: rerun after an interruption and every step continues where it stopped (demos that
# exist are kept, training resumes from runs/train/<expert>/checkpoint.pt).
#
#   scripts/train-all.sh                 # everything
#   scripts/train-all.sh lift_pc lift_rgb   # only these experts
#   scripts/train-all.sh --demos-only       # only the demonstrations (runs/data/<task>.hdf5)
#   OMNID_TRAIN_JOBS=2 OMNID_TIME_LIMIT_MIN=60 scripts/train-all.sh   # two at a time, 60 min each per run
#   OMNID_RUNS_DIR=/tmp/r OMNID_MODELS_DIR=/tmp/m scripts/train-all.sh  # elsewhere than runs/, config/models/
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
build="${OMNID_BUILD_DIR:-$root/build}"
runs="${OMNID_RUNS_DIR:-$root/runs}"
# Successful scripted demos per task (seed 1000). Stack gets more: its episodes have three stages
# (pick, carry, place) against lift's one, and 120 demos left its experts picking in under 12 %
# of episodes (docs/results.md).
# Every demo records each camera's semantic mask (omnid-sim --masks); the masks change no image
# and no random stream, so experts that do not read them train on exactly what they did before.
# Stack has 300 demos since the mask experts (docs/training.md, "Mask experts"); the experts
# trained before read the first 200 (--max-demos 200), which are the same episodes.
lift_demos="${OMNID_DEMOS:-120}"
stack_demos="${OMNID_DEMOS:-300}"
jobs="${OMNID_TRAIN_JOBS:-1}"
limit="${OMNID_TIME_LIMIT_MIN:-90}"
threads="${OMNID_TRAIN_THREADS:-$(( $(nproc) / jobs ))}"; [ "$threads" -ge 1 ] || threads=1
mkdir -p "$runs/data" "$runs/train"
py="${OMNID_TRAIN_PYTHON:-/usr/bin/python3}"   # the interpreter that runs omnid_train

# Steps are below omnid_train's defaults so that all six experts train in one working day on the
# 2-core machine; the loss curves in config/models/<expert>/loss.png show where each stopped.
# stack_state gets 2000 steps: lift_state's loss was flat from step 2000 (0.053) to 4000 (0.046),
# and a blind expert is the weak parent whatever its steps.
# lift_rgb gets a warm restart to 5000: at 2000 its loss was still falling and its first chunk
# landed a median 6.6 cm from the cube (the probe, docs/training.md) against lift_pc's 1.0 cm;
# at 5000 it lands 1.0 cm from it.
# stack_rgb and stack_pc get the same warm restart, to 6000: stack_rgb's chunk went from 10.6 cm
# to 6.3 cm from the red cube and its picks from 2 to 29 of 350 episodes; stack_pc's probe did
# not move (9.5 -> 10.1 cm; docs/training.md, docs/results.md).
# lift_bev and stack_bev: OmniD's BEV encoder over all three views (docs/training.md, "BEV
# encoder"), batch 32 (omnid_train's bev default). lift_bev is what shipped: a 3000-step schedule
# that a session's time limit stopped at step 1077 ("3000@1077"), then a warm restart on a new
# 1800-step schedule from those weights ("+1800": --init-from, so the LR warms up again and the
# optimizer starts fresh), then that run resumed on a 3300-step schedule ("3300": 1500 more steps;
# docs/results.md, "BEV expert").
#
# Steps: "N" trains a cosine schedule to N (resuming a checkpoint); "N@S" the same schedule
# stopped after step S (--stop-at); "N,M" then resumes it on a new M-step schedule; "+N" warm-starts
# a new N-step run in runs/train/<expert>.warm from the stages before (--init-from), and the
# stages after it resume that run.
# lift_mask and stack_mask: the RGB experts with semantic masks as input channels, warm-started
# from lift_rgb and stack_rgb (their colour filters kept, the mask channels starting at zero).
# lift_rgb_dit: lift_rgb's encoders on the diffusion transformer backbone, from scratch, a 1500-step
# schedule on one thread (it shared the machine with the mask experts' training). The shipped
# expert is the export at step 1000, where the session's time ran out (resume with --time-limit-min
# 0.01 exports a checkpoint); this row trains the whole schedule.
# stack_bev: lift_bev's weights trained on stack (--init-from, --refit-normalization: the proprio
# range fitted to the stack demos; --action-normalization-from: stack_mask_pad's action range, so the
# two compose), with stack_mask_pad's windows (--pad-after 15); from scratch it would need lift_bev's
# 2.5 h of training and more. What shipped: 1500 steps with the action range fitted to all 300
# demos, which differs from stack_mask_pad's (fitted to stack_rgb's 200) by 9e-5 m in one bound, so
# the server refused to compose them; then "+300" steps with stack_mask_pad's action range.
# stack_mask_pad: stack_mask trained on, with windows to each episode's last frame (--pad-after
# 15 = horizon - 1). A stack demo ends on the step that releases the cube, so with the default
# pad the 7 frames before the release were never an observation; stack_mask held the cube on the
# block and never let go (docs/results.md). A 2000-step schedule (27/50 stacked on nominal), then
# a warm restart on a 4000-step one (36/50).
# lift_rgb_dual: lift_rgb widened to Imit-Diff's dual resolution (--hires-factor 2: each view also
# read at 168 x 168 through a light second ResNet, fused FPN-style; an 80 crop so that the maps
# agree), on the lift demos rendered at 168 (task lift_hires); 500 steps (11 min here), a short
# schedule that fit the end of a session.
# The optional last field is more omnid_train arguments for every stage; {models} is the folder
# the experts are exported to.
# name        task   modality    cameras      steps  [arguments]
experts=(
  "lift_state  lift  state      -            4000"
  "lift_pc     lift  pointcloud front,side   3000"
  "lift_rgb    lift  rgb        front,wrist  2000,5000"
  "stack_state stack state      -            2000   --max-demos 200"
  "stack_pc    stack pointcloud front,side   3000,6000 --max-demos 200"
  "stack_rgb   stack rgb        front,wrist  2000,6000 --max-demos 200"
  "lift_bev    lift  bev        front,side,wrist  3000@1077,+1800,3300"
  "stack_bev   stack bev        front,side,wrist  1500,+300 --init-from {models}/lift_bev --refit-normalization --pad-after 15 --action-normalization-from {models}/stack_mask_pad"
  "lift_mask   lift  rgb        front,wrist  1000   --init-from {models}/lift_rgb --mask-labels 1"
  "stack_mask  stack rgb        front,wrist  3500   --init-from {models}/stack_rgb --mask-labels 2"
  "lift_rgb_dit lift rgb        front,wrist  1500   --backbone transformer --threads 1"
  "stack_mask_pad stack rgb      front,wrist  2000,4000 --init-from {models}/stack_mask --pad-after 15"
  "lift_rgb_dual lift_hires rgb front,wrist  500 --init-from {models}/lift_rgb --hires-factor 2 --crop 80x80"
)

demos_only=0
if [ "${1:-}" = "--demos-only" ]; then demos_only=1; shift; fi
wanted=("$@")
want() { [ ${#wanted[@]} -eq 0 ] && return 0; for w in "${wanted[@]}"; do [ "$w" = "$1" ] && return 0; done; return 1; }

[ -x "$build/bin/omnid-sim" ] || bash scripts/build.sh

task_wanted() {  # a task whose demos some wanted expert (or --demos-only) needs
  [ "$demos_only" = 1 ] && return 0
  local e name task rest
  for e in "${experts[@]}"; do
    read -r name task rest <<< "$e"
    [ "$task" = "$1" ] && want "$name" && return 0
  done
  return 1
}

# lift_hires: the lift demos (same seeds) with front and wrist rendered at 168 x 168, for the
# dual-resolution expert (docs/training.md, "Dual-resolution experts").
for task in lift stack lift_hires; do
  task_wanted "$task" || continue
  f="$runs/data/$task.hdf5"
  sim_task="${task%_hires}" sizes=()
  [ "$sim_task" != "$task" ] && sizes=(--camera-size front=168,wrist=168)
  n="${sim_task}_demos"; n="${!n}"
  if [ ! -f "$f" ]; then
    echo "== demos: $task ($n successful episodes, seed 1000)"
    "$build/bin/omnid-sim" demos --task "$sim_task" --episodes "$n" --seed 1000 --parallel "$(nproc)" --masks \
      "${sizes[@]}" --out "$f.tmp"
    mv "$f.tmp" "$f"
  fi
done

[ "$demos_only" = 1 ] && exit 0

last_step() {
  [ -f "$1/train_log.csv" ] || { echo 0; return; }
  /usr/bin/python3 -c "import csv,sys; r=list(csv.DictReader(open(sys.argv[1]))); print(int(r[-1]['step']) if r else 0)" "$1/train_log.csv"
}

train_one() {
  local name=$1 task=$2 modality=$3 cameras=$4 steps=$5 more=${6:-}
  local models="${OMNID_MODELS_DIR:-config/models}"
  local dir="$runs/train/$name" dest="$models/$name"
  local extra=()
  read -r -a extra <<< "${more//\{models\}/$models}"
  mkdir -p "$runs/train"
  if ! mkdir "$dir.lock" 2>/dev/null; then echo "== $name: another run holds $dir.lock, skipped"; return 0; fi
  trap 'rmdir "$dir.lock" 2>/dev/null' RETURN
  # steps "2000,5000" is a warm restart: a 2000-step cosine schedule, then --resume on a new
  # 5000-step schedule from that checkpoint (the LR comes back up and decays again). After a
  # "+N" stage the run is runs/train/<expert>.warm, and later stages resume that one.
  local s stop target cur="$dir"
  for s in ${steps//,/ }; do
    [ "${s#+}" != "$s" ] && cur="$dir.warm"
  done
  if [ -f "$dir/DONE" ]; then echo "== $name: done"; else
    local run="$dir" finished=1 stage_extra=() i
    for s in ${steps//,/ }; do
      local args=(--data "$runs/data/$task.hdf5" --seed 0 --threads "$threads" --time-limit-min "$limit")
      if [ "${s#+}" != "$s" ]; then
        local from="$run"
        run="$dir.warm" target="${s#+}"
        [ "$(last_step "$run")" -ge "$target" ] && continue
        args+=(--out "$run" --steps "$target")
        if [ -f "$run/checkpoint.pt" ]; then args+=(--resume); else args+=(--init-from "$from"); fi
        echo "== train $name: warm restart from $from, $target steps (log $run/train_log.csv)"
        # The row's own --init-from starts the first stage; a warm stage starts from the one before.
        stage_extra=()
        for ((i = 0; i < ${#extra[@]}; i++)); do
          if [ "${extra[$i]}" = --init-from ]; then i=$((i + 1)); else stage_extra+=("${extra[$i]}"); fi
        done
      else
        stage_extra=("${extra[@]}")
        stop="${s#*@}"; s="${s%@*}"; [ "$stop" = "$s" ] && stop=""
        target="${stop:-$s}"
        [ "$(last_step "$run")" -ge "$target" ] && continue
        args+=(--out "$run" --steps "$s")
        if [ "$run" = "$dir" ] && [[ " ${extra[*]} " != *" --init-from "* ]]; then
          args+=(--modality "$modality")
          [ "$cameras" != "-" ] && args+=(--cameras "$cameras")
        fi
        [ -n "$stop" ] && args+=(--stop-at "$stop")
        [ -f "$run/checkpoint.pt" ] && args+=(--resume)
        echo "== train $name: $modality on $task, to step $target of $s (log $run/train_log.csv)"
      fi
      PYTHONPATH=training nice "$py" -m omnid_train "${args[@]}" "${stage_extra[@]}"
      # A stage is finished only when its schedule is complete (a time limit checkpoints and
      # stops early; the next run resumes the same stage).
      if [ "$(last_step "$run")" -lt "$target" ]; then finished=0; break; fi
    done
    if [ "$finished" = 1 ]; then touch "$dir/DONE"; fi
  fi
  local src="$cur"
  if [ -f "$src/weights.safetensors" ]; then
    mkdir -p "$dest"
    cp "$src/expert.yaml" "$src/weights.safetensors" "$src/train_log.csv" "$src/loss.png" "$dest/"
    if [ -f "$src/eval.json" ]; then cp "$src/eval.json" "$dest/"; fi
  fi
}

pids=()
for e in "${experts[@]}"; do
  read -r name task modality cameras steps more <<< "$e"
  want "$name" || continue
  train_one "$name" "$task" "$modality" "$cameras" "$steps" "$more" &
  pids+=($!)
  while [ "$(jobs -rp | wc -l)" -ge "$jobs" ]; do sleep 5; done
done
status=0
for p in "${pids[@]}"; do wait "$p" || status=1; done
exit $status
