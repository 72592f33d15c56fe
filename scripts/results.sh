#!/usr/bin/env bash
# The MCDP-style results table (docs/results.md): every single expert and the chosen compositions
# of a task's policy, on every omnid-sim variant, N closed-loop episodes per cell on the same seeds,
# through omnid-server with the shipped experts (config/server.yaml).
#
#   scripts/results.sh                       # lift, 50 episodes per cell, every variant
#   OMNID_RESULTS_EPISODES=20 OMNID_RESULTS_VARIANTS="nominal camera_shift" scripts/results.sh
#   OMNID_RESULTS_TASK=stack OMNID_RESULTS_PARALLEL=4 scripts/results.sh
#   scripts/results.sh lift_pc composed      # only these columns
#   OMNID_RESULTS_SAMPLER=ddim:50 scripts/results.sh   # every cell with this sampler
#
# Resumable: a cell whose JSON exists is kept (delete it to rerun). Cells go to
# runs/results/<task>/<variant>/<column>.json; at the end the table is printed
# (python3 -m omnid_train.results_table), which docs/results.md records.
# Columns: each expert alone (--weights E=1), "composed" = the policy's default weights,
# "gated" = the gated policy <task>_gated (if config/policies/<task>_gated.yaml exists).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
build="${OMNID_BUILD_DIR:-$root/build}"
task="${OMNID_RESULTS_TASK:-lift}"
episodes="${OMNID_RESULTS_EPISODES:-50}"
seed="${OMNID_RESULTS_SEED:-20000}"
parallel="${OMNID_RESULTS_PARALLEL:-2}"   # episodes in flight; a cell's result does not depend on it
sampler="${OMNID_RESULTS_SAMPLER:-}"      # e.g. ddim:50; empty: each policy's own sampler
variants=(${OMNID_RESULTS_VARIANTS:-nominal background lighting camera_shift distractors object_color depth_noise})
out="${OMNID_RESULTS_DIR:-$root/runs/results}/$task"
[ -x "$build/bin/omnid-server" ] || bash scripts/build.sh

source scripts/lib/server.sh
omnid_start_server "$build/bin" config/server.yaml --metrics-listen ""
port=$OMNID_PORT

experts=$(PYTHONPATH="$build/python" /usr/bin/python3 -c "
import sys; from omnid_client import PolicyClient
print(' '.join(e['name'] for e in PolicyClient(sys.argv[1]).describe(sys.argv[2])['experts']))" "127.0.0.1:$port" "$task")
columns=($experts composed)
[ -f "config/policies/${task}_gated.yaml" ] && columns+=(gated)
wanted=("$@")
want() { [ ${#wanted[@]} -eq 0 ] && return 0; for w in "${wanted[@]}"; do [ "$w" = "$1" ] && return 0; done; return 1; }

total=0; for v in "${variants[@]}"; do for c in "${columns[@]}"; do want "$c" && total=$((total + 1)); done; done
n=0
for v in "${variants[@]}"; do
  mkdir -p "$out/$v"
  for c in "${columns[@]}"; do
    want "$c" || continue
    n=$((n + 1))
    f="$out/$v/$c.json"
    if [ -f "$f" ]; then echo "[$n/$total] $v $c: kept $f"; continue; fi
    args=(--task "$task" --variant "$v" --episodes "$episodes" --seed "$seed" --parallel "$parallel" --quiet
          --server "127.0.0.1:$port")
    [ -n "$sampler" ] && args+=(--sampler "$sampler")
    case "$c" in
      composed) args+=(--policy "$task") ;;
      gated) args+=(--policy "${task}_gated") ;;
      *) args+=(--policy "$task" --weights "$c=1") ;;
    esac
    start=$(date +%s)
    "$build/bin/omnid-sim" rollout "${args[@]}" --json "$f.tmp" > /dev/null
    mv "$f.tmp" "$f"
    echo "[$n/$total] $v $c: $(/usr/bin/python3 -c "import json,sys; r=json.load(open(sys.argv[1])); lo,hi=r['success_rate_wilson95']; print('%d/%d [%.2f, %.2f], %s %d' % (r['successes'], r['episodes'], lo, hi, r.get('subgoal', 'subgoal'), r.get('subgoals', -1)))" "$f"), $(( $(date +%s) - start )) s"
  done
done
PYTHONPATH=training /usr/bin/python3 -m omnid_train.results_table "$out"
echo "The same episodes, counting those that reached the task's first stage (lift grasp, stack pick):"
PYTHONPATH=training /usr/bin/python3 -m omnid_train.results_table "$out" --subgoal
