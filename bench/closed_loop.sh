#!/bin/bash
# docs/performance.md's closed-loop latency table: lift_gated (50 DDIM steps) against the few-step
# policies, each with the robot sending its chunk's two frames with the request and with the older
# frame sent ahead as it is rendered (omnid-sim --observe-ahead), one robot at a time, the same
# seeds, one server, so every ratio compares runs of the same minute.
#   bench/closed_loop.sh [EPISODES] [POLICY...]
# Run with nothing else on the machine; prints a table and writes JSON under $OMNID_MEASURE_DIR.
set -u
cd "$(dirname "${BASH_SOURCE[0]}")/.."
episodes=${1:-10}
shift || true
policies=${*:-lift_gated lift_dit_cm_gated lift_dit_cm_gated_bf16}
M=${OMNID_MEASURE_DIR:-runs/measure/closed_loop}
mkdir -p "$M"
port=${OMNID_BENCH_PORT:-50820}
echo "== load"
uptime
build/bin/omnid-server --config "${OMNID_BENCH_CONFIG:-config/server.yaml}" --listen 127.0.0.1:$port --metrics-listen "" > "$M/server.log" 2>&1 &
spid=$!
trap 'kill $spid 2> /dev/null' EXIT
build/bin/omnid-cli --server 127.0.0.1:$port health --wait 300 > /dev/null || { echo "server did not start"; exit 1; }
for p in $policies; do  # one warm-up episode each, not counted
  build/bin/omnid-sim rollout --task lift --episodes 1 --seed 19999 --quiet --server 127.0.0.1:$port \
    --policy "$p" > /dev/null
done
for rep in 1 2; do  # alternated twice: the lower median of the two is reported
  for p in $policies; do
    for mode in with_request ahead; do
      flag=""
      [ $mode = ahead ] && flag=--observe-ahead
      build/bin/omnid-sim rollout --task lift --episodes "$episodes" --seed 20000 --parallel 1 --quiet \
        --server 127.0.0.1:$port --policy "$p" $flag --json "$M/${p}_${mode}_$rep.json" > /dev/null ||
        echo "failed: $p $mode"
    done
  done
done
/usr/bin/python3 - "$M" $policies <<'PY'
import json, sys
d, policies = sys.argv[1], sys.argv[2:]
def read(p, mode):
    runs = [json.load(open(f"{d}/{p}_{mode}_{k}.json")) for k in (1, 2)]
    runs.sort(key=lambda r: r["latency_ms"]["p50"])
    return runs[0]
base = {m: read(policies[0], m)["latency_ms"]["p50"] for m in ("with_request", "ahead")}
print(f"| policy | frames | successes | p50 ms | p99 ms | {policies[0]}'s p50 / this p50 |")
print("|---|---|---|---|---|---|")
for p in policies:
    for mode in ("with_request", "ahead"):
        r = read(p, mode)
        l = r["latency_ms"]
        print(f"| {p} | {'both with the request' if mode == 'with_request' else 'older one ahead'} | "
              f"{r['successes']}/{r['episodes']} | {l['p50']:.2f} | {l['p99']:.2f} | {base[mode] / l['p50']:.1f}x |")
PY
echo "== done $(date -u +%H:%M)"
uptime
