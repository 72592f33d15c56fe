#!/usr/bin/env bash
# The BEV rows of docs/results.md ("BEV expert", "stack_bev"): OmniD's BEV expert
# (config/models/<task>_bev) alone, composed with fixed weights (config/policies/<task>_bev.yaml) and,
# where config/policies/<task>_bev_gated.yaml exists, gated, 50 episodes a cell on seeds S..S+49
# (OMNID_SEED, default 20000: the seeds of the lift and stack tables, so the rows pair with their
# other columns), against a server started here
# on the shipped experts. Cells already in the output folder are kept (delete one to rerun it).
#
#   scripts/eval-bev.sh table      # lift_bev, composed_bev[, gated_bev] (OMNID_COLUMNS) on all seven variants
#   scripts/eval-bev.sh views      # the camera ablation: the BEV expert served with front only,
#                                  # front + side, on OMNID_VARIANTS (default nominal background camera_shift)
#   scripts/eval-bev.sh sweep      # w_bev against w_rgb (OMNID_WEIGHTS, default 0.25 0.5 0.75) on
#                                  # OMNID_VARIANTS (default nominal background camera_shift)
#   OMNID_SEED=30000 scripts/eval-bev.sh table   # -> docs/results/lift_bev/seed30000
#   OMNID_TASK=stack scripts/eval-bev.sh table   # stack_bev, composed with stack_mask_pad
#                                  # (config/policies/stack_bev.yaml), ddim 10 as the stack table,
#                                  # -> docs/results/stack_bev/seed20000 (mask_noise added)
#
# Then: python3 -m omnid_train.results_table docs/results/lift_ddim50/seed20000 docs/results/lift_bev/seed20000
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
mode="${1:-table}"
task="${OMNID_TASK:-lift}"
case "$task" in
  lift) partner=lift_rgb; all_variants="nominal background lighting camera_shift distractors object_color depth_noise" ;;
  stack) partner=stack_mask_pad; export OMNID_PARALLEL="${OMNID_PARALLEL:-4}"
         all_variants="nominal background lighting camera_shift distractors object_color depth_noise mask_noise" ;;
  *) echo "OMNID_TASK: lift or stack, not $task" >&2; exit 2 ;;
esac
bev="${task}_bev"
episodes="${OMNID_EPISODES:-50}"
seed="${OMNID_SEED:-20000}"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

# The shipped models and policies, plus the camera-ablation experts cut from lift_bev
# (python3 -m omnid_train.bev_views: the same weights, fewer views) and their policy.
source scripts/lib/cells.sh
omnid_link_shipped "$root" "$tmp"
if [ "$mode" = views ]; then
  PYTHONPATH=training /usr/bin/python3 -m omnid_train.bev_views "config/models/$bev" "$tmp/models/${bev}_front" --cameras front
  PYTHONPATH=training /usr/bin/python3 -m omnid_train.bev_views "config/models/$bev" "$tmp/models/${bev}_front_side" \
    --cameras front,side
  cat > "$tmp/policies/${bev}_views.yaml" <<YAML
name: ${bev}_views
experts: [$bev, ${bev}_front_side, ${bev}_front]
weights: {$bev: 1.0, ${bev}_front_side: 0.0, ${bev}_front: 0.0}
sampler: {kind: ddim, steps: $([ "$task" = lift ] && echo 50 || echo 10)}
composition: convex
YAML
fi
omnid_cells_server "$root" "$tmp"
export OMNID_SEED="$seed" OMNID_EPISODES="$episodes"
cell() { local json=$1; shift; omnid_cell "$json" "$task" "$@"; }  # cell OUT_JSON VARIANT POLICY [args]

case "$mode" in
  table)
    out="${OMNID_OUT:-docs/results/$bev/seed$seed}"
    for v in ${OMNID_VARIANTS:-$all_variants}; do
      columns="$bev composed_bev"
      [ -f "config/policies/${bev}_gated.yaml" ] && columns="$columns gated_bev"
      for c in ${OMNID_COLUMNS:-$columns}; do
        case "$c" in
          "$bev") cell "$out/$v/$bev.json" "$v" "$bev" --weights "$bev=1" ;;
          composed_bev) cell "$out/$v/composed_bev.json" "$v" "$bev" ;;
          gated_bev) cell "$out/$v/gated_bev.json" "$v" "${bev}_gated" ;;
          *) echo "OMNID_COLUMNS: unknown column $c ($bev, composed_bev, gated_bev)" >&2; exit 2 ;;
        esac
      done
    done ;;
  views)
    out="${OMNID_OUT:-docs/results/${bev}_views/seed$seed}"
    for v in ${OMNID_VARIANTS:-nominal background camera_shift}; do
      cell "$out/$v/${bev}_front.json" "$v" "${bev}_views" --weights "${bev}_front=1"
      cell "$out/$v/${bev}_front_side.json" "$v" "${bev}_views" --weights "${bev}_front_side=1"
    done ;;
  sweep)
    # The weight sweep as cells (paired with every other column of the row): w_bev in
    # OMNID_WEIGHTS (default 0.25 0.5 0.75), the partner (lift_rgb, stack_mask_pad) 1 - w_bev;
    # w_bev 0 and 1 are the partner's and the BEV expert's columns.
    out="${OMNID_OUT:-docs/results/$bev/seed$seed}"
    for v in ${OMNID_VARIANTS:-nominal background camera_shift}; do
      for w in ${OMNID_WEIGHTS:-0.25 0.5 0.75}; do
        r=$(/usr/bin/python3 -c "import sys; print(round(1 - float(sys.argv[1]), 6))" "$w")
        cell "$out/$v/composed_bev_w$w.json" "$v" "$bev" --weights "$bev=$w,$partner=$r"
      done
    done ;;
  *) echo "usage: scripts/eval-bev.sh table|views|sweep" >&2; exit 2 ;;
esac
