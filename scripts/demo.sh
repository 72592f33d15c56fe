#!/usr/bin/env bash
# The main job, for now: install, build, start omnid-server on the demo policy of two Gaussian
# experts (config/server.yaml), call it from omnid-cli and from the Python client, print the
# composed chunk and the applied weights, stop the server.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
export OMNID_BUILD_DIR="${OMNID_BUILD_DIR:-$root/build}"
bin="$OMNID_BUILD_DIR/bin"

echo "== install dependencies"
bash scripts/install-deps.sh
echo "== build"
bash scripts/build.sh > "$OMNID_BUILD_DIR.build.log" 2>&1 || { tail -50 "$OMNID_BUILD_DIR.build.log"; exit 1; }

port=$(/usr/bin/python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
mport=$(/usr/bin/python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
log="$(mktemp -t omnid-demo-server.XXXXXX.log)"
echo "== start omnid-server on 127.0.0.1:$port (metrics :$mport, log $log)"
"$bin/omnid-server" --config config/server.yaml --listen "127.0.0.1:$port" --metrics-listen "127.0.0.1:$mport" > "$log" 2>&1 &
server_pid=$!
trap 'kill -TERM $server_pid 2>/dev/null || true' EXIT
for _ in $(seq 100); do
  grep -q "omnid-server: serving" "$log" && break
  kill -0 $server_pid 2>/dev/null || { cat "$log"; exit 1; }
  sleep 0.1
done
cli="$bin/omnid-cli --server 127.0.0.1:$port"

echo "== omnid-cli health / list"
$cli health
$cli list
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

echo "== stop the server (SIGTERM drains and exits 0)"
kill -TERM $server_pid
wait $server_pid && echo "omnid-server exited 0"
trap - EXIT
