#!/usr/bin/env bash
# Trains the shipped learned gate of a task, config/models/<task>_gate (plugin gate_learned,
# docs/gates.md), over the trained experts of OMNID_GATE_EXPERTS that exist (default <task>_pc and
# <task>_rgb: the experts of config/policies/<task>_gated.yaml; at least two), on demonstrations of
# the task recorded under every omnid-sim variant, with fixed seeds. The blind proprio expert
# <task>_state is left out by default: it has the lowest denoising loss on the demos (it fits their
# average motion) yet fails in closed loop, so a gate trained on the denoising loss would lean on it
# (docs/gates.md). Resumable and idempotent: demos that exist are kept; training resumes from
# runs/train/<task>_gate/checkpoint.pt; a finished gate is only retrained when its experts changed.
#
#   scripts/train-gates.sh                 # lift_gate, then stack_gate (each if its experts exist)
#   scripts/train-gates.sh stack           # only stack_gate
#   OMNID_GATE_DEMOS=6 OMNID_GATE_STEPS=300 scripts/train-gates.sh lift   # smaller (shipped: 10 demos, 500 steps)
#   OMNID_MODELS_DIR=/elsewhere OMNID_RUNS_DIR=/tmp/runs scripts/train-gates.sh lift  # other folders
#   OMNID_GATE_NAME=lift_bev_gate OMNID_GATE_EXPERTS="lift_pc lift_rgb lift_bev" \
#     scripts/train-gates.sh lift   # another gate of the task, over other experts
# The gate's expert names are those config/policies/<task>.yaml (OMNID_GATE_POLICY) gives the
# expert folders, else the folder names.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
build="${OMNID_BUILD_DIR:-$root/build}"
runs="${OMNID_RUNS_DIR:-$root/runs}"
demos="${OMNID_GATE_DEMOS:-10}"      # successful episodes per variant
steps="${OMNID_GATE_STEPS:-500}"
threads="${OMNID_GATE_THREADS:-2}"
limit="${OMNID_TIME_LIMIT_MIN:-90}"   # per session: checkpoint, export and stop; rerun to finish
models="${OMNID_MODELS_DIR:-config/models}"   # the experts' folders; the gate goes beside them
# dead_depth and dead_rgb (the front camera's depth invalid, its RGB black) teach the gate to move weight
# off an expert whose sensor died (it moved weight toward the point-cloud expert
# when depth was blank without them); the chained sensor-health gate (config/models/<task>_health) backs it up.
variants=(nominal background lighting camera_shift distractors object_color depth_noise dead_depth dead_rgb)
mkdir -p "$runs/data" "$runs/train"

train_gate() {
  local task=$1
  local name=${OMNID_GATE_NAME:-${task}_gate}
  local dir="$runs/train/$name" dest="$models/$name"
  local experts=() names stamp data=()

  for e in ${OMNID_GATE_EXPERTS:-${task}_pc ${task}_rgb}; do
    [ -f "$models/$e/expert.yaml" ] && [ -f "$models/$e/weights.safetensors" ] && experts+=("$models/$e")
  done
  if [ ${#experts[@]} -lt 2 ]; then
    echo "train-gates: need at least two trained $task experts in $models (have ${#experts[@]}); run scripts/train-all.sh first" >&2
    return 1
  fi
  # The names the task's policy gives these experts (config/policies/<task>.yaml, if it exists), else
  # the folder names: the gate matches the policy's experts by name.
  names=$(/usr/bin/python3 - "${OMNID_GATE_POLICY:-config/policies/$task.yaml}" "${experts[@]}" <<'PY'
import os, sys
policy, dirs = sys.argv[1], sys.argv[2:]
by_model = {}
if os.path.exists(policy):
    import yaml
    for e in (yaml.safe_load(open(policy)) or {}).get("experts", []):
        name, model = (e, e) if isinstance(e, str) else (e["name"], e.get("model", e["name"]))
        by_model[model] = name
print(",".join(by_model.get(os.path.basename(d), os.path.basename(d)) for d in dirs))
PY
  )
  echo "== gate $name over: ${experts[*]} (as $names)"

  [ -x "$build/bin/omnid-sim" ] || bash scripts/build.sh

  # One demo file per variant; seeds 3000, 3100, ... (disjoint from train-all.sh's 1000). The demos
  # carry semantic masks (omnid-sim --masks; they change no image); a gate over a mask expert
  # also sees mask_noise (seed 3900), the detector failing, so it learns to move weight off it.
  local vars=("${variants[@]}")
  for e in "${experts[@]}"; do
    grep -Eq "mask_labels: [1-9]" "$e/expert.yaml" && { vars+=(mask_noise); break; }
  done
  data=()
  for i in "${!vars[@]}"; do
    v=${vars[$i]}
    f="$runs/data/${task}_gate_${v}_${demos}.hdf5"
    if [ ! -f "$f" ]; then
      echo "== demos: $task, variant $v ($demos successful episodes, seed $((3000 + 100 * i)))"
      "$build/bin/omnid-sim" demos --task "$task" --variant "$v" --episodes "$demos" --seed $((3000 + 100 * i)) \
        --masks --out "$f.tmp"
      mv "$f.tmp" "$f"
    fi
    data+=("$f")
  done

  # What the gate was trained from: the experts' weights and the schedule. A change restarts it.
  stamp=$( { for e in "${experts[@]}"; do echo "$e"; sha256sum < "$e/weights.safetensors"; done
             echo "names=$names steps=$steps demos=$demos ${vars[*]}"; } | sha256sum | cut -d' ' -f1)
  if [ -f "$dir/STAMP" ] && [ "$(cat "$dir/STAMP")" != "$stamp" ]; then
    echo "== $name: the experts or the schedule changed since $dir was trained; starting afresh"
    rm -rf "$dir"
  fi
  mkdir -p "$dir"
  echo "$stamp" > "$dir/STAMP"

  if [ -f "$dir/DONE" ]; then
    echo "== $name: done"
  else
    joined() { local IFS=,; echo "$*"; }
    args=(--experts "$(joined "${experts[@]}")" --names "$names" --data "$(joined "${data[@]}")" --out "$dir"
          --steps "$steps" --seed 0 --threads "$threads" --time-limit-min "$limit" --ckpt-every 50)
    [ -f "$dir/checkpoint.pt" ] && args+=(--resume)
    echo "== train $name: $steps steps (log $dir/train_log.csv)"
    PYTHONPATH=training nice /usr/bin/python3 -m omnid_train.gate "${args[@]}"
    if /usr/bin/python3 -c "import csv,sys; r=list(csv.DictReader(open('$dir/train_log.csv'))); sys.exit(0 if r and int(r[-1]['step'])>=$steps else 1)"; then
      touch "$dir/DONE"
    fi
  fi

  if [ -f "$dir/DONE" ] && [ -f "$dir/gate.yaml" ]; then
    mkdir -p "$dest"
    cp "$dir/gate.yaml" "$dir/weights.safetensors" "$dir/train_log.csv" "$dir/loss.png" "$dest/"
    [ -f "$dir/eval.json" ] && cp "$dir/eval.json" "$dest/"
    echo "== $name: exported to $dest (a policy uses it with 'gate: $name')"
  fi
}

tasks=("$@")
if [ ${#tasks[@]} -gt 0 ]; then
  for t in "${tasks[@]}"; do train_gate "$t"; done
else
  # Every task whose camera experts are trained (lift always ships them).
  for t in lift stack; do
    if [ -f "$models/${t}_pc/weights.safetensors" ] || [ "$t" = lift ]; then train_gate "$t"; fi
  done
fi
