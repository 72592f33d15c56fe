#!/bin/bash
# docs/performance.md's "2026-12-22: the transformer's GELU, BF16 experts" figures: dp_native before
# and after (the vectorized GELU and the bf16 kernel), fp32 against bf16, alone and end to end.
#   bench/kernels_figures.sh OLD_DP_NATIVE_DIR
# OLD_DP_NATIVE_DIR holds the baseline build's libomnid_dp_native.so and dp_native/*.so (copy them
# from build/plugins before rebuilding); the old build serves from a copy of build/plugins with
# those swapped in. Run with nothing else on the machine; prints as it goes.
set -u
cd "$(dirname "${BASH_SOURCE[0]}")/.."
old=${1:?usage: bench/kernels_figures.sh OLD_DP_NATIVE_DIR}
export PYTHONPATH=build/python:training
M=${OMNID_MEASURE_DIR:-runs/measure/kernels}; mkdir -p "$M"
root=$(pwd)
rm -rf "$M/old_plugins" "$M/old_policies" "$M/old_experiments"; cp -r build/plugins "$M/old_plugins"
cp "$old/libomnid_dp_native.so" "$M/old_plugins/"; cp "$old"/dp_native/*.so "$M/old_plugins/dp_native/"
mkdir -p "$M/old_policies" "$M/old_experiments"  # only the policies measured; no experiments
cp config/policies/lift_dit_cm_gated.yaml config/policies/lift_gated.yaml "$M/old_policies/"
sed -e "s#^plugin_dirs:.*#plugin_dirs: [$root/$M/old_plugins]#" -e "s#^model_repository:.*#model_repository: $root/config/models#" \
  -e "s#^policies:.*#policies: [$root/$M/old_policies]#" -e "s#^experiments:.*#experiments: [$root/$M/old_experiments]#" \
  config/server.yaml > "$M/server_old.yaml"
echo "== load"; uptime

echo "== 1. one expert, one thread: old build, new build fp32, new build bf16 (alternated twice)"
for rep in 1 2; do
  for e in lift_rgb_dit_cm lift_pc_cm lift_rgb; do
    build/bin/omnid-bench-expert --expert config/models/$e --batches 1,16 --min-time 0.4 --threads 1 \
      --plugin "$M/old_plugins/libomnid_dp_native.so" > "$M/expert_${e}_old_$rep.json" 2> /dev/null || echo "failed old $e"
    build/bin/omnid-bench-expert --expert config/models/$e --batches 1,16 --min-time 0.4 --threads 1 \
      > "$M/expert_${e}_new_$rep.json" 2> /dev/null || echo "failed new $e"
    if [ -d config/models/${e}_bf16 ]; then
      build/bin/omnid-bench-expert --expert config/models/${e}_bf16 --batches 1,16 --min-time 0.4 --threads 1 \
        > "$M/expert_${e}_bf16_$rep.json" 2> /dev/null || echo "failed bf16 $e"
    fi
  done
done
/usr/bin/python3 - "$M" <<'PY'
import glob, json, os, sys
rows = {}
for f in sorted(glob.glob(sys.argv[1] + "/expert_*.json")):
    e, build, rep = os.path.basename(f)[len("expert_"):-len(".json")].rsplit("_", 2)
    for r in json.load(open(f))["rows"]:
        rows.setdefault((e, r["batch"], build), []).append((r["encode_ms"]["median"], r["step_ms"]["median"]))
for (e, b, build), v in sorted(rows.items()):
    v.sort()
    enc, step = v[len(v) // 2 - (len(v) % 2 == 0)]  # the lower median of the repeats
    print("%-16s B=%-3d %-5s encode %8.3f ms  step %8.3f ms" % (e, b, build, enc, step))
PY

echo "== 2. closed-loop latency, 10 lift episodes one at a time (seeds 20000-20009)"
for srv in old new; do
  cfg=config/server.yaml; [ $srv = old ] && cfg=$M/server_old.yaml
  build/bin/omnid-server --config $cfg --listen 127.0.0.1:50810 --metrics-listen "" > "$M/server_$srv.log" 2>&1 &
  spid=$!
  build/bin/omnid-cli --server 127.0.0.1:50810 health --wait 120 > /dev/null
  policies="lift_gated lift_dit_cm_gated"; [ $srv = new ] && policies="$policies lift_dit_cm_gated_bf16"
  for p in $policies; do
    build/bin/omnid-sim rollout --task lift --episodes 10 --seed 20000 --parallel 1 --quiet --server 127.0.0.1:50810 \
      --policy $p --json "$M/closed_${srv}_$p.json" > /dev/null
    /usr/bin/python3 -c "import json,sys; r=json.load(open(sys.argv[1])); print('%-4s %-24s %d/%d  p50 %.2f ms  p99 %.2f ms' % (sys.argv[2], sys.argv[3], r['successes'], r['episodes'], r['latency_ms']['p50'], r['latency_ms'].get('p99', 0)))" \
      "$M/closed_${srv}_$p.json" $srv $p
  done
  kill $spid; wait $spid 2> /dev/null
done

echo "== 3. paced robots over StreamPredict (a chunk every 0.8 s each, deadline 0.8 s, PNG)"
build/bin/omnid-bench --config "$M/server_old.yaml" --policy lift_dit_cm_gated --robots 192,256 --paced --mode stream \
  --systems omnid --encodings png --duration 15 --json "$M/paced_old_lift_dit_cm_gated.json" > "$M/paced_old.log" 2>&1
for p in lift_dit_cm_gated lift_dit_cm_gated_bf16; do
  build/bin/omnid-bench --config config/server.yaml --policy $p --robots 192,256 --paced --mode stream \
    --systems omnid --encodings png --duration 15 --json "$M/paced_new_$p.json" > "$M/paced_new_$p.log" 2>&1
done
/usr/bin/python3 - "$M"/paced_old_*.json "$M"/paced_new_*.json <<'PY'
import json, os, sys
for f in sys.argv[1:]:
    for r in json.load(open(f))["results"]:
        print("%-34s %3d robots %-6s %6.1f chunks/s  misses %4d of %5d  p50 %6.1f  p99 %6.1f ms  server %.2f ms/chunk" % (
            os.path.basename(f)[len("paced_"):-len(".json")], r["robots"], r["mode"], r["chunks_per_s"],
            r["deadline_misses"], r["chunks"], r["latency_ms"]["p50"], r["latency_ms"]["p99"], r["server_cpu_ms_per_chunk"]))
PY

echo "== 4. per-stage profile (new build)"
for p in lift_dit_cm_gated lift_dit_cm_gated_bf16; do
  /usr/bin/python3 bench/profile.py --policy $p --batch 1,16 --rounds 30 --encoding png --json "$M/profile_$p.json" 2>&1 | tail -24
done
echo "== done $(date)"; uptime
