#!/usr/bin/env bash
# One Gaussian-policy request (config/policies/gab.yaml: two experts, DDIM 10 steps) through gRPC,
# from the C++ client (omnid-cli --repeat) and from the Python client, N calls each, one at a time.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${OMNID_BUILD_DIR:-$root/build}"
n="${1:-500}"
port=$(/usr/bin/python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
log="$(mktemp)"
"$build/bin/omnid-server" --config "$root/config/server.yaml" --listen "127.0.0.1:$port" --metrics-listen "" > "$log" 2>&1 &
pid=$!
trap 'kill -TERM $pid 2>/dev/null || true; rm -f "$log"' EXIT
for _ in $(seq 100); do grep -q "omnid-server: serving" "$log" && break; sleep 0.1; done
echo "machine: $(nproc) cores, load average $(cut -d' ' -f1-3 /proc/loadavg)"
"$build/bin/omnid-cli" --server "127.0.0.1:$port" predict gab --proprio 0,0,0,0 --seed 1 --repeat "$n" \
  | /usr/bin/python3 -c 'import json,sys; l=json.load(sys.stdin)["client_latency_ms"]; print("C++ client    (%d calls): p50 %.3f ms  p95 %.3f ms  p99 %.3f ms" % (l["requests"], l["p50"], l["p95"], l["p99"]))'
PYTHONPATH="$build/python" /usr/bin/python3 - "127.0.0.1:$port" "$n" <<'PY'
import sys, time
import numpy as np
from omnid_client import PolicyClient
c = PolicyClient(sys.argv[1])
obs = [dict(proprio=np.zeros(4, np.float32))] * 2
c.predict("gab", obs, seed=0)
lat = []
for i in range(int(sys.argv[2])):
    t0 = time.perf_counter()
    c.predict("gab", obs, seed=i)
    lat.append((time.perf_counter() - t0) * 1e3)
print("Python client (%d calls): p50 %.3f ms  p95 %.3f ms  p99 %.3f ms" % ((len(lat),) + tuple(np.percentile(lat, [50, 95, 99]))))
PY
