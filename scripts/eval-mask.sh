#!/usr/bin/env bash
# The mask rows of docs/results.md ("Mask experts"): the semantic-mask expert of a task
# (config/models/M, M = OMNID_MASK_EXPERT, default <task>_mask) alone, composed with fixed weights
# (config/policies/M.yaml) and gated (config/policies/M_gated.yaml, where it exists), 50 episodes a cell on seeds
# S..S+49 (OMNID_SEED, default 20000: the seeds of the lift and stack tables, so the rows pair
# with their columns), on the seven variants and mask_noise, against a server started here on the
# shipped experts. omnid-sim renders the masks because the policy's DescribePolicy asks for them.
# Cells already in the output folder are kept (delete one to rerun it).
#
#   scripts/eval-mask.sh stack                 # -> docs/results/stack_mask/seed20000
#   OMNID_MASK_EXPERT=stack_mask_pad scripts/eval-mask.sh stack   # -> docs/results/stack_mask_pad/seed20000
#   OMNID_COLUMNS=lift_mask OMNID_VARIANTS="nominal distractors" scripts/eval-mask.sh lift
#   OMNID_WEIGHTS="0.5 0.75" OMNID_PARTNER=stack_pc scripts/eval-mask.sh sweep stack   # w_mask cells
#   scripts/eval-mask.sh control lift runs/train/lift_rgb_ft   # another expert folder alone, as a
#                                  # column named after the folder (OMNID_VARIANTS, default nominal
#                                  # distractors): the no-mask control of docs/results.md
#
# Then: python3 -m omnid_train.results_table docs/results/stack docs/results/stack_mask/seed20000
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
mode="${1:-}"
case "$mode" in sweep|control) task="${2:-}" ;; *) task="$mode" ;; esac
case "$task" in lift|stack) ;; *) echo "usage: scripts/eval-mask.sh lift|stack | sweep lift|stack | control lift|stack DIR" >&2; exit 2 ;; esac
export OMNID_SEED="${OMNID_SEED:-20000}"
mask="${OMNID_MASK_EXPERT:-${task}_mask}"
out="${OMNID_OUT:-docs/results/$mask/seed$OMNID_SEED}"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
source scripts/lib/cells.sh
omnid_link_shipped "$root" "$tmp"
if [ "$mode" = control ]; then
  extra="$(cd "${3:?control needs an expert folder}" && pwd)"
  name="$(basename "$extra")"
  ln -sfn "$extra" "$tmp/models/$name"
  printf 'name: control\nexperts: [%s]\nsampler: {kind: ddim, steps: %s}\n' "$name" \
    "$([ "$task" = lift ] && echo 50 || echo 10)" > "$tmp/policies/control.yaml"
fi
omnid_cells_server "$root" "$tmp"
# Stack episodes run up to 300 steps: four in flight keep both cores busy between requests.
[ "$task" = stack ] && export OMNID_PARALLEL="${OMNID_PARALLEL:-4}"

variants=${OMNID_VARIANTS:-nominal background lighting camera_shift distractors object_color depth_noise mask_noise}
if [ "$mode" = control ]; then
  for v in ${OMNID_VARIANTS:-nominal distractors}; do
    omnid_cell "$out/$v/$name.json" "$task" "$v" control
  done
  exit 0
fi
if [ "$mode" = sweep ]; then
  partner="${OMNID_PARTNER:-${task}_pc}"
  for v in ${OMNID_VARIANTS:-nominal}; do
    for w in ${OMNID_WEIGHTS:-0.5 0.75 0.9}; do
      r=$(/usr/bin/python3 -c "import sys; print(round(1 - float(sys.argv[1]), 6))" "$w")
      omnid_cell "$out/$v/composed_mask_w$w.json" "$task" "$v" "$mask" \
        --weights "$mask=$w,$partner=$r"
    done
  done
  exit 0
fi
columns="$mask composed_mask"
[ -f "config/policies/${mask}_gated.yaml" ] && columns="$columns gated_mask"
for v in $variants; do
  for c in ${OMNID_COLUMNS:-$columns}; do
    case "$c" in
      "$mask") omnid_cell "$out/$v/$c.json" "$task" "$v" "$mask" --weights "$c=1" ;;
      composed_mask) omnid_cell "$out/$v/$c.json" "$task" "$v" "$mask" ;;
      gated_mask) omnid_cell "$out/$v/$c.json" "$task" "$v" "${mask}_gated" ;;
      *) echo "OMNID_COLUMNS: unknown column $c ($mask, composed_mask, gated_mask)" >&2; exit 2 ;;
    esac
  done
done
PYTHONPATH=training /usr/bin/python3 -m omnid_train.results_table "$out"
