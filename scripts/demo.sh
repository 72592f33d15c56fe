#!/usr/bin/env bash
# The main job: install, build, start omnid-server with the shipped experts (config/server.yaml),
# run a short closed-loop comparison on lift under a shift (the composed policy against each of its
# single experts, the 50-step gated policy and the best shipped one, the gated 2-step transformer
# student lift_dit_cm_gated; each row with its success and its p50 latency), print that table,
# write a rollout video and a weight-sweep plot, stop the server and say where the files are.
# Without trained experts it falls back to the Gaussian demo policy: calls from omnid-cli and the
# Python client, the composed chunk and the applied weights.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
export OMNID_BUILD_DIR="${OMNID_BUILD_DIR:-$root/build}"
bin="$OMNID_BUILD_DIR/bin"

echo "== install dependencies"
bash scripts/install-deps.sh
echo "== build"
mkdir -p "$OMNID_BUILD_DIR"
bash scripts/build.sh > "$OMNID_BUILD_DIR/build.log" 2>&1 || { tail -50 "$OMNID_BUILD_DIR/build.log"; exit 1; }

source scripts/lib/server.sh
mport=$(omnid_free_port)
omnid_start_server "$bin" config/server.yaml --metrics-listen "127.0.0.1:$mport"
port=$OMNID_PORT
echo "== omnid-server on 127.0.0.1:$port (metrics :$mport, log $OMNID_SERVER_LOG)"
cli="$bin/omnid-cli --server 127.0.0.1:$port"

echo "== omnid-cli health / list"
$cli health
$cli list
out="${OMNID_DEMO_DIR:-$root/runs/demo}"
mkdir -p "$out"

if [ -f config/policies/lift.yaml ]; then
  # The main job: trained experts composed in closed loop on lift under a shift.
  variant="${OMNID_DEMO_VARIANT:-camera_shift}"
  episodes="${OMNID_DEMO_EPISODES:-12}"
  sim="$bin/omnid-sim"
  experts=$(PYTHONPATH="$OMNID_BUILD_DIR/python" /usr/bin/python3 -c "
import sys; from omnid_client import PolicyClient
print(' '.join(e['name'] for e in PolicyClient(sys.argv[1]).describe('lift')['experts']))" "127.0.0.1:$port")
  rows="composed $experts"
  [ -f config/policies/lift_gated.yaml ] && rows="$rows gated"
  # Today's best shipped policy: the gated transformer consistency student at 2 steps.
  [ -f config/policies/lift_dit_cm_gated.yaml ] && rows="$rows gated_fewstep"
  echo "== closed loop on lift, variant $variant, $episodes episodes each (same seeds): composed vs single experts"
  run() {  # name, policy, extra args...
    local name=$1 policy=$2; shift 2
    "$sim" rollout --task lift --variant "$variant" --episodes "$episodes" --seed 7000 --parallel 2 --quiet \
      --server "127.0.0.1:$port" --policy "$policy" --json "$out/$name.json" "$@" > /dev/null
  }
  run composed lift
  for e in $experts; do run "$e" lift --weights "$e=1"; done
  case " $rows " in *" gated "*) run gated lift_gated ;; esac
  case " $rows " in *" gated_fewstep "*) run gated_fewstep lift_dit_cm_gated ;; esac
  /usr/bin/python3 - "$out" $rows <<'PY'
import json, sys
out, names = sys.argv[1], sys.argv[2:]
what = {"composed": "lift, 3 experts, DDIM 50", "gated": "lift_gated, DDIM 50",
        "gated_fewstep": "lift_dit_cm_gated, 2 steps"}
print("%-14s %-28s %9s %18s %10s %12s" % ("row", "policy", "success", "Wilson 95%", "mean len", "p50 latency"))
for n in names:
    r = json.load(open("%s/%s.json" % (out, n)))
    lo, hi = r["success_rate_wilson95"]
    print("%-14s %-28s %4d/%-4d [%5.2f, %5.2f]   %8.1f %9.1f ms" % (
        n, what.get(n, "lift, %s alone, DDIM 50" % n), r["successes"], r["episodes"], lo, hi,
        r["mean_episode_length"], r["latency_ms"]["p50"]))
PY
  echo "== rollout video of the composed policy"
  "$sim" rollout --task lift --variant "$variant" --episodes 1 --seed 7000 --quiet --server "127.0.0.1:$port" \
    --policy lift --video "$out/lift_composed.mp4" --frames "$out/lift_composed.png" --json "$out/video.json" > /dev/null
  set -- $experts
  echo "== weight sweep $1 vs $2 (nominal and $variant)"
  "$sim" sweep --server "127.0.0.1:$port" --policy lift --task lift --experts "$1,$2" --grid 0.25 \
    --episodes "${OMNID_DEMO_SWEEP_EPISODES:-4}" --variant "nominal,$variant" --seed 7100 --parallel 2 \
    --csv "$out/sweep.csv" --png "$out/sweep.png" > /dev/null
  echo "files: $out/{$(echo $rows | tr ' ' ',')}.json, $out/lift_composed.mp4, $out/lift_composed.png, $out/sweep.csv, $out/sweep.png"
else
# No trained experts shipped yet: the Gaussian demo policy.
echo "== omnid-cli predict gab --weights ga=0.3,gb=0.7 (DDIM 10 steps, 200 calls for latency)"
$cli predict gab --proprio 0,0,0,0 --weights ga=0.3,gb=0.7 --seed 1 --repeat 200

echo "== Python client: composed chunk mean vs w*mean_a + (1-w)*mean_b"
PYTHONPATH="$OMNID_BUILD_DIR/python" /usr/bin/python3 - "127.0.0.1:$port" <<'PY'
import sys, time
import numpy as np
from omnid_client import PolicyClient

c = PolicyClient(sys.argv[1])
obs = [dict(proprio=np.zeros(4, np.float32))] * 2
mean_a, mean_b = np.array([-0.5, -0.25, 0.0, 0.25]), np.array([0.5, 0.25, 0.0, -0.25])
for w in (0.0, 0.3, 0.7, 1.0):
    chunks = np.stack([c.predict("gab", obs, weights={"ga": w, "gb": 1 - w}, seed=s).actions for s in range(40)])
    print("w_a=%.1f  mean %s  expected %s" % (w, np.round(chunks.mean(axis=(0, 1)), 3),
                                              np.round(w * mean_a + (1 - w) * mean_b, 3)))
r = c.predict("gab", obs, weights={"ga": 0.3, "gb": 0.7}, seed=1)
print("chunk (first 4 of %d steps):\n%s" % (r.actions.shape[0], np.round(r.actions[:4], 3)))
print("applied weights", r.applied_weights, "source", r.weight_source, "timings_us", r.timings)
lat = []
for i in range(200):
    t0 = time.perf_counter()
    c.predict("gab", obs, seed=i)
    lat.append((time.perf_counter() - t0) * 1e3)
print("python client latency over 200 calls (DDIM 10 steps): p50 %.3f ms  p95 %.3f ms  p99 %.3f ms"
      % tuple(np.percentile(lat, [50, 95, 99])))
PY
fi

echo "== stop the server (SIGTERM drains and exits 0)"
kill -TERM $OMNID_SERVER_PID
wait $OMNID_SERVER_PID && echo "omnid-server exited 0"
trap - EXIT
