# Sourced by the scripts that fill results cells one JSON at a time (eval-bev.sh, eval-mask.sh).
#
#   omnid_cells_server ROOT TMP      a server on every shipped model and policy (linked into
#                                    TMP/models, TMP/policies, where the caller may add more
#                                    before calling), on a free loopback port; sets OMNID_ADDR
#   omnid_cell JSON TASK VARIANT POLICY [omnid-sim rollout args...]
#                                    one cell of OMNID_EPISODES (default 50) episodes on seeds
#                                    OMNID_SEED.. (default 20000); kept if JSON exists
source "$(dirname "${BASH_SOURCE[0]}")/server.sh"

omnid_link_shipped() {  # omnid_link_shipped ROOT TMP
  mkdir -p "$2/models" "$2/policies"
  for d in "$1"/config/models/*/; do ln -sfn "$d" "$2/models/$(basename "$d")"; done
  for f in "$1"/config/policies/*.yaml; do ln -sf "$f" "$2/policies/"; done
}

omnid_cells_server() {
  local root=$1 tmp=$2
  cat > "$tmp/server.yaml" <<YAML
metrics_listen: ''
plugin_dirs: [$root/${OMNID_BUILD_DIR:-build}/plugins]
model_repository: $tmp/models
policies: [$tmp/policies]
outcomes_db: $tmp/outcomes.sqlite
YAML
  omnid_start_server "$root/${OMNID_BUILD_DIR:-build}/bin" "$tmp/server.yaml"
  trap 'kill -TERM $OMNID_SERVER_PID 2>/dev/null || true; wait $OMNID_SERVER_PID 2>/dev/null || true; rm -rf "'"$tmp"'"' EXIT
  OMNID_ADDR="127.0.0.1:$OMNID_PORT"
}

omnid_cell() {
  local json=$1 task=$2 variant=$3 policy=$4
  shift 4
  [ -f "$json" ] && { echo "kept $json"; return 0; }
  mkdir -p "$(dirname "$json")"
  echo "$(date +%T) seed ${OMNID_SEED:-20000} $task $variant $(basename "$json" .json)"
  "${OMNID_BUILD_DIR:-build}/bin/omnid-sim" rollout --task "$task" --variant "$variant" \
    --episodes "${OMNID_EPISODES:-50}" --seed "${OMNID_SEED:-20000}" --parallel "${OMNID_PARALLEL:-2}" \
    --quiet --server "$OMNID_ADDR" --policy "$policy" "$@" --json "$json.tmp"
  mv "$json.tmp" "$json"
  /usr/bin/python3 -c "import json,sys; r=json.load(open(sys.argv[1])); print('  %d/%d, %s %d' % (r['successes'], r['episodes'], r.get('subgoal', 'subgoal'), r.get('subgoals', -1)))" "$json"
}
