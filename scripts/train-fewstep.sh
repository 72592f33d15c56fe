#!/usr/bin/env bash
# Reproduces the shipped few-step experts from the shipped lift experts (docs/training.md,
# "Few-step experts"): for each camera expert, an EDM teacher warm-started from it, a consistency
# student distilled from that teacher, and a rectified-flow expert warm-started from it. Every run
# keeps the parent's observation encoder frozen (the students see the parent's features) and trains
# the U-Net (steps sized so that all six train in one working day on the 2-core machine beside the
# BEV experts; the loss curves in config/models/<expert>/loss.png show where each stopped). Resumable: rerun after an interruption and each run continues from
# runs/train/<expert>/checkpoint.pt; finished runs are skipped.
#
#   scripts/train-fewstep.sh                       # everything
#   scripts/train-fewstep.sh lift_pc_edm lift_pc_cm  # only these
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
runs="${OMNID_RUNS_DIR:-$root/runs}"
limit="${OMNID_TIME_LIMIT_MIN:-90}"
threads="${OMNID_TRAIN_THREADS:-$(nproc)}"
data="$runs/data/lift.hdf5"
[ -f "$data" ] || OMNID_DEMOS="${OMNID_DEMOS:-120}" bash scripts/train-all.sh --demos-only

# name          objective    source (init / teacher)   steps  [extra trainer arguments]
# The *_dit_* pair puts the family on the diffusion transformer: an EDM teacher with lift_rgb's
# (frozen) encoder and a fresh transformer (--backbone transformer swaps the network, keeping the
# encoder), then a consistency student distilled from it.
experts=(
  "lift_pc_edm    edm          config/models/lift_pc       3000"
  "lift_rgb_edm   edm          config/models/lift_rgb      2000"
  "lift_pc_cm     consistency  config/models/lift_pc_edm   2000"
  "lift_rgb_cm    consistency  config/models/lift_rgb_edm  2000"
  "lift_pc_flow   flow         config/models/lift_pc       1500"
  "lift_rgb_flow  flow         config/models/lift_rgb      1500"
  "lift_rgb_dit_edm edm        config/models/lift_rgb      4000  --backbone transformer"
  "lift_rgb_dit_cm  consistency config/models/lift_rgb_dit_edm 2000"
)

wanted=("$@")
want() { [ ${#wanted[@]} -eq 0 ] && return 0; for w in "${wanted[@]}"; do [ "$w" = "$1" ] && return 0; done; return 1; }

for e in "${experts[@]}"; do
  read -r name objective source steps extra <<< "$e"
  want "$name" || continue
  dir="$runs/train/$name" dest="config/models/$name"
  mkdir -p "$runs/train"
  if [ ! -f "$dir/DONE" ]; then
    args=(--data "$data" --objective "$objective" --out "$dir" --steps "$steps" --seed 0 --freeze-encoder
          --threads "$threads" --time-limit-min "$limit")
    if [ "$objective" = consistency ]; then args+=(--distill-from "$source"); else args+=(--init-from "$source"); fi
    [ -n "$extra" ] && read -r -a more <<< "$extra" && args+=("${more[@]}")
    [ -f "$dir/checkpoint.pt" ] && args+=(--resume)
    echo "== train $name: $objective from $source, $steps steps (log $dir/train_log.csv)"
    PYTHONPATH=training nice /usr/bin/python3 -m omnid_train "${args[@]}"
    last=$(/usr/bin/python3 -c "import csv,sys; r=list(csv.DictReader(open(sys.argv[1]))); print(int(r[-1]['step']) if r else 0)" "$dir/train_log.csv")
    [ "$last" -ge "$steps" ] && touch "$dir/DONE"
  fi
  if [ -f "$dir/DONE" ]; then
    mkdir -p "$dest"
    cp "$dir/expert.yaml" "$dir/weights.safetensors" "$dir/train_log.csv" "$dir/loss.png" "$dir/eval.json" "$dest/"
    echo "== $name: in $dest"
  else
    echo "== $name: stopped before step $steps; rerun to resume" >&2
    exit 1
  fi
done
