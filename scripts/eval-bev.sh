#!/usr/bin/env bash
# The BEV rows of docs/results.md ("BEV expert"): OmniD's BEV expert (config/models/lift_bev) alone,
# composed with fixed weights (config/policies/lift_bev) and, where config/policies/lift_bev_gated.yaml
# exists (not shipped yet), gated, 50 episodes a
# cell on seeds S..S+49 (OMNID_SEED, default 20000: the seeds of the 50-step lift table, so the
# rows pair with its lift_pc / lift_rgb / composed / gated columns), against a server started here
# on the shipped experts. Cells already in the output folder are kept (delete one to rerun it).
#
#   scripts/eval-bev.sh table      # lift_bev, composed_bev[, gated_bev] (OMNID_COLUMNS) on all seven variants
#   scripts/eval-bev.sh views      # the camera ablation: the BEV expert served with front only,
#                                  # front + side, on OMNID_VARIANTS (default nominal background camera_shift)
#   scripts/eval-bev.sh sweep      # w_bev against w_rgb (OMNID_WEIGHTS, default 0.25 0.5 0.75) on
#                                  # OMNID_VARIANTS (default nominal background camera_shift)
#   OMNID_SEED=30000 scripts/eval-bev.sh table   # -> docs/results/lift_bev/seed30000
#
# Then: python3 -m omnid_train.results_table docs/results/lift_ddim50/seed20000 docs/results/lift_bev/seed20000
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
mode="${1:-table}"
episodes="${OMNID_EPISODES:-50}"
seed="${OMNID_SEED:-20000}"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

# The shipped models and policies, plus the camera-ablation experts cut from lift_bev
# (python3 -m omnid_train.bev_views: the same weights, fewer views) and their policy.
source scripts/lib/cells.sh
omnid_link_shipped "$root" "$tmp"
if [ "$mode" = views ]; then
  PYTHONPATH=training /usr/bin/python3 -m omnid_train.bev_views config/models/lift_bev "$tmp/models/lift_bev_front" --cameras front
  PYTHONPATH=training /usr/bin/python3 -m omnid_train.bev_views config/models/lift_bev "$tmp/models/lift_bev_front_side" \
    --cameras front,side
  cat > "$tmp/policies/lift_bev_views.yaml" <<'YAML'
name: lift_bev_views
experts: [lift_bev, lift_bev_front_side, lift_bev_front]
weights: {lift_bev: 1.0, lift_bev_front_side: 0.0, lift_bev_front: 0.0}
sampler: {kind: ddim, steps: 50}
composition: convex
YAML
fi
omnid_cells_server "$root" "$tmp"
export OMNID_SEED="$seed" OMNID_EPISODES="$episodes"
cell() { local json=$1; shift; omnid_cell "$json" lift "$@"; }  # cell OUT_JSON VARIANT POLICY [args]

case "$mode" in
  table)
    out="${OMNID_OUT:-docs/results/lift_bev/seed$seed}"
    for v in ${OMNID_VARIANTS:-nominal background lighting camera_shift distractors object_color depth_noise}; do
      columns="lift_bev composed_bev"
      [ -f config/policies/lift_bev_gated.yaml ] && columns="$columns gated_bev"
      for c in ${OMNID_COLUMNS:-$columns}; do
        case "$c" in
          lift_bev) cell "$out/$v/lift_bev.json" "$v" lift_bev --weights lift_bev=1 ;;
          composed_bev) cell "$out/$v/composed_bev.json" "$v" lift_bev ;;
          gated_bev) cell "$out/$v/gated_bev.json" "$v" lift_bev_gated ;;
          *) echo "OMNID_COLUMNS: unknown column $c (lift_bev, composed_bev, gated_bev)" >&2; exit 2 ;;
        esac
      done
    done ;;
  views)
    out="${OMNID_OUT:-docs/results/lift_bev_views/seed$seed}"
    for v in ${OMNID_VARIANTS:-nominal background camera_shift}; do
      cell "$out/$v/lift_bev_front.json" "$v" lift_bev_views --weights lift_bev_front=1
      cell "$out/$v/lift_bev_front_side.json" "$v" lift_bev_views --weights lift_bev_front_side=1
    done ;;
  sweep)
    # The weight sweep as cells (paired with every other column of the row): w_bev in
    # OMNID_WEIGHTS (default 0.25 0.5 0.75), w_rgb = 1 - w_bev; w_bev 0 and 1 are the lift_rgb
    # and lift_bev columns.
    out="${OMNID_OUT:-docs/results/lift_bev/seed$seed}"
    for v in ${OMNID_VARIANTS:-nominal background camera_shift}; do
      for w in ${OMNID_WEIGHTS:-0.25 0.5 0.75}; do
        r=$(/usr/bin/python3 -c "import sys; print(round(1 - float(sys.argv[1]), 6))" "$w")
        cell "$out/$v/composed_bev_w$w.json" "$v" lift_bev --weights "lift_bev=$w,lift_rgb=$r"
      done
    done ;;
  *) echo "usage: scripts/eval-bev.sh table|views|sweep" >&2; exit 2 ;;
esac
