#!/bin/bash
# The idle-machine figures of docs/performance.md (2026-12-21): dp_native v3 against v4, 16 robots
# end to end, paced robots over streams and unary, the per-stage profile, the first request after
# readiness and closed-loop latency. Run with nothing else on the machine; prints as it goes.
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export PYTHONPATH=build/python:training
export OMNID_MEASURE_DIR="${OMNID_MEASURE_DIR:-runs/measure}"; M=$OMNID_MEASURE_DIR; mkdir -p "$M"
echo "== load"; uptime
echo "== 1. dp_native x86-64-v3 against x86-64-v4 (omnid-bench-expert, alternated twice)"
for rep in 1 2; do
  for e in lift_rgb_dit_cm lift_pc_cm lift_rgb; do
    for isa in x86-64-v3 x86-64-v4; do
      OMNID_DP_NATIVE_ISA=$isa build/bin/omnid-bench-expert --expert config/models/$e --batches 1,16 \
        --min-time 0.4 > $M/isa_${e}_${isa}_$rep.json 2> /dev/null || echo "failed $e $isa"
    done
  done
done
/usr/bin/python3 - <<'PY'
import glob, json, os
for f in sorted(glob.glob(os.environ.get("OMNID_MEASURE_DIR", "runs/measure") + "/isa_*.json")):
    d = json.load(open(f))
    for r in d["rows"]:
        print("%-48s isa %-10s B=%-3d encode %8.3f ms  step %8.3f ms  step %.0f GFLOP/s (%.2f of its GEMM peak %s)" % (
            f.rsplit("/", 1)[1], d["isa"], r["batch"], r["encode_ms"]["median"], r["step_ms"]["median"],
            r["step_gflops"], r["step_peak_fraction"], d["gemm_peak_gflops"]))
PY
echo "== 2. lift_dit_cm_gated, 16 closed-loop robots over streams, PNG: x86-64-v3 against v4 (alternated)"
for rep in 1 2; do
  for isa in x86-64-v3 x86-64-v4; do
    OMNID_DP_NATIVE_ISA=$isa build/bin/omnid-bench --config config/server.yaml --policy lift_dit_cm_gated \
      --robots 16 --systems omnid --encodings png --duration 10 --mode stream --json $M/e2e_${isa}_$rep.json \
      2>&1 | grep -E "omnid|chunks" | tail -3
  done
done
echo "== 3. paced robots over streams and unary, lift_dit_cm_gated (v4)"
build/bin/omnid-bench --config config/server.yaml --policy lift_dit_cm_gated --robots 128,192,256 --paced \
  --mode stream,unary --systems omnid --encodings png --duration 15 --json $M/paced.json 2>&1 | tail -12
echo "== 4. per-stage profile"
for p in lift_dit_cm_gated lift_gated; do
  /usr/bin/python3 bench/profile.py --policy $p --batch 1,16 --rounds 30 --encoding png --json $M/profile_$p.json 2>&1 | tail -40
done
echo "== 5. first request after readiness"
/usr/bin/python3 bench/warmup.py --policies lift_dit_cm_gated,lift_gated,lift,stack_mask_pad,gab --json $M/warmup.json 2>&1 | tail -10
echo "== 6. closed-loop p50 latency, lift_gated (DDIM 50) against lift_dit_cm_gated (2 steps), same seeds"
build/bin/omnid-server --config config/server.yaml --listen 127.0.0.1:50800 --metrics-listen "" > $M/server6.log 2>&1 &
spid=$!
build/bin/omnid-cli --server 127.0.0.1:50800 health --wait 120
for p in lift_gated lift_dit_cm_gated; do
  build/bin/omnid-sim rollout --task lift --episodes 10 --seed 20000 --parallel 1 --quiet --server 127.0.0.1:50800 \
    --policy $p --json $M/closed_$p.json > /dev/null
  /usr/bin/python3 -c "import json,sys; r=json.load(open(sys.argv[1])); print(sys.argv[2], r['successes'], '/', r['episodes'], 'p50', round(r['latency_ms']['p50'], 2), 'ms p99', round(r['latency_ms'].get('p99', 0), 2))" $M/closed_$p.json $p
done
kill $spid; wait $spid
echo "== done $(date)"; uptime
