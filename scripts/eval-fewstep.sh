#!/usr/bin/env bash
# The few-step success table (docs/results.md, "Few-step experts"): each student alone, composed
# and gated, on the five clean lift variants, 50 episodes a cell on seeds S..S+49 (OMNID_SEED,
# default 20000: the 50-step table's first seed set), against a server started here on the shipped
# config. Cells already in the output folder are skipped. python3 -m omnid_train.fewstep_table
# pools the seed sets against the 50-step parents (docs/results.md, "Few-step experts").
#
#   scripts/eval-fewstep.sh cm     # the consistency students (lift_cm, lift_cm_gated)
#   scripts/eval-fewstep.sh flow   # the rectified-flow experts (lift_flow, lift_flow_gated)
#   scripts/eval-fewstep.sh dit_cm # the transformer consistency student (lift_dit_cm[_gated], and
#                                  # lift_rgb_dit_cm alone; its partner lift_pc_cm is the cm row's)
#   OMNID_SEED=30000 scripts/eval-fewstep.sh flow   # -> docs/results/lift_fewstep/seed30000
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
family="${1:-flow}"
episodes="${OMNID_EPISODES:-50}"
seed="${OMNID_SEED:-20000}"
default_out=docs/results/lift_fewstep
[ "$seed" = 20000 ] || default_out="$default_out/seed$seed"
out="${OMNID_OUT:-$default_out}"
bin="${OMNID_BUILD_DIR:-build}/bin"
port="${OMNID_PORT:-50091}"
tmp="$(mktemp -d)"
trap 'kill "$server" 2>/dev/null || true; rm -rf "$tmp"' EXIT
# dit_cm also runs the transformer consistency student's EDM teacher alone (not shipped: the
# teachers are not served; 10 Heun steps, 19 network evaluations a chunk).
policy_dirs="$root/config/policies"
if [ "$family" = dit_cm ]; then
  mkdir -p "$tmp/policies"
  cat > "$tmp/policies/lift_dit_edm.yaml" <<YAML
name: lift_dit_edm
experts: [{name: lift_rgb, model: lift_rgb_dit_edm}]
sampler: {kind: edm, steps: 10, method: heun}
YAML
  policy_dirs="$policy_dirs, $tmp/policies"
fi
cat > "$tmp/server.yaml" <<YAML
listen: 127.0.0.1:$port
metrics_listen: ''
plugin_dirs: [$root/${OMNID_BUILD_DIR:-build}/plugins]
model_repository: $root/config/models
policies: [$policy_dirs]
outcomes_db: $tmp/outcomes.sqlite
YAML
nice "$bin/omnid-server" --config "$tmp/server.yaml" > "$tmp/server.log" 2>&1 &
server=$!
for _ in $(seq 60); do grep -q "serving" "$tmp/server.log" && break; sleep 1; done
for variant in nominal background lighting camera_shift object_color; do
  mkdir -p "$out/$variant"
  cells=("lift_${family}_gated:" "lift_${family}:" "lift_pc_${family}:lift_pc" "lift_rgb_${family}:lift_rgb")
  [ "$family" = dit_cm ] && cells=("lift_dit_cm_gated:" "lift_dit_cm:" "lift_rgb_dit_cm:lift_rgb" "lift_dit_edm:")
  for cell in "${cells[@]}"; do
    name="${cell%%:*}" only="${cell#*:}"
    json="$out/$variant/$name.json"
    [ -f "$json" ] && continue
    policy="$name" args=()
    if [ -n "$only" ]; then policy="lift_${family}"; args=(--weights "$only=1"); fi
    echo "$(date +%T) seed $seed $variant $name"
    "$bin/omnid-sim" rollout --task lift --variant "$variant" --episodes "$episodes" --seed "$seed" \
      --parallel 2 --quiet --server "127.0.0.1:$port" --policy "$policy" "${args[@]}" --json "$json"
  done
done
