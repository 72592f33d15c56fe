#!/usr/bin/env bash
# How a policy's success depends on the number of DDIM steps: scripts/results.sh's columns (each
# expert alone, composed, gated) on one variant and one seed set, once per step count, then a
# table and a plot (python3 -m omnid_train.sampler_steps). docs/results.md records it.
#
#   scripts/sampler-steps.sh                 # lift, nominal, seeds 20000-20049, 5 10 20 50 100 steps
#   OMNID_STEPS_VARIANT=lighting scripts/sampler-steps.sh 10 50
#   OMNID_RESULTS_TASK=stack OMNID_STEPS_COLUMNS="stack_pc stack_rgb composed" scripts/sampler-steps.sh
#
# Resumable like results.sh (a cell whose JSON exists is kept). Cells go to
# runs/sampler_steps/ddim<K>/<task>/<variant>/<column>.json.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
task="${OMNID_RESULTS_TASK:-lift}"
variant="${OMNID_STEPS_VARIANT:-nominal}"
out="${OMNID_STEPS_DIR:-$root/runs/sampler_steps}"
columns="${OMNID_STEPS_COLUMNS:-lift_pc lift_rgb composed gated}"
steps=("$@")
[ ${#steps[@]} -gt 0 ] || steps=(5 10 20 50 100)
for k in "${steps[@]}"; do
  echo "== ddim:$k"
  OMNID_RESULTS_TASK="$task" OMNID_RESULTS_SAMPLER="ddim:$k" OMNID_RESULTS_DIR="$out/ddim$k" \
    OMNID_RESULTS_VARIANTS="$variant" scripts/results.sh $columns | grep '^\['
done
PYTHONPATH=training /usr/bin/python3 -m omnid_train.sampler_steps "$out" --task "$task" --variant "$variant" \
  --png "$out/${task}_${variant}.png"
echo "plot: $out/${task}_${variant}.png"
