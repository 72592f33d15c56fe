#!/usr/bin/env bash
# Fuzzing and sanitizers: builds build-fuzz/ with clang, ASan + UBSan and libFuzzer, then
#   scripts/fuzz.sh                      every fuzz target for 60 s each
#   scripts/fuzz.sh --runs 1000000       every target for 1M executions (docs/hardening.md's run)
#   scripts/fuzz.sh --time 20 fuzz_config
#   scripts/fuzz.sh --unit-tests         also the unit tests under ASan + UBSan (CI does both)
# Corpora grow in build-fuzz/corpus/<target> (seeded by fuzz/make_seeds.py from the test data);
# a crash leaves its input in build-fuzz/crashes/ and fails the script. Prints one line per target:
# executions, executions/s, corpus size, and the result.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${OMNID_FUZZ_BUILD_DIR:-$root/build-fuzz}"
jobs="${OMNID_JOBS:-$(nproc)}"
time_s=60 runs="" unit=0 build_only=0 targets=()
while [ $# -gt 0 ]; do
  case "$1" in
    --time) time_s="$2"; shift 2 ;;
    --runs) runs="$2"; shift 2 ;;
    --unit-tests) unit=1; shift ;;
    --build-only) build_only=1; shift ;;
    -h|--help) sed -n 2,9p "$0"; exit 0 ;;
    -*) echo "fuzz.sh: unknown option $1" >&2; exit 2 ;;
    *) targets+=("$1"); shift ;;
  esac
done
[ ${#targets[@]} -gt 0 ] || targets=(fuzz_request fuzz_config fuzz_safetensors fuzz_http)
command -v clang++ >/dev/null || { echo "fuzz.sh: clang++ not found (scripts/install-deps.sh installs clang)" >&2; exit 1; }

echo "== fuzz: build $build (clang, address,undefined, libFuzzer)"
mkdir -p "$build"
CC=clang CXX=clang++ cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DOMNID_WERROR=ON \
  -DOMNID_FUZZ=ON -DOMNID_SANITIZE=address,undefined -DOMNID_BUILD_SIM=OFF -DOMNID_BUILD_BENCH=OFF \
  > "$build/configure.log" 2>&1 || { cat "$build/configure.log"; exit 1; }
build_targets=("${targets[@]}" omnid_client_python)
[ $unit -eq 1 ] && build_targets+=(omnid_unit_tests omnid_plugin_faulty omnid_plugin_abi_major_mismatch \
  omnid_plugin_abi_minor_newer omnid_plugin_no_entry)
cmake --build "$build" -j "$jobs" --target "${build_targets[@]}"
[ $build_only -eq 1 ] && exit 0

export ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1:allocator_may_return_null=1}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}"
status=0
if [ $unit -eq 1 ]; then
  echo "== fuzz: unit tests under ASan + UBSan"
  "$build/bin/omnid_unit_tests" --gtest_brief=1 || status=1
fi

OMNID_PYTHON_DIR="$build/python" /usr/bin/python3 "$root/fuzz/make_seeds.py" "$build/seeds"
mkdir -p "$build/crashes"
for t in "${targets[@]}"; do
  kind="${t#fuzz_}"
  corpus="$build/corpus/$t"
  mkdir -p "$corpus"
  limit=(-max_total_time="$time_s")
  [ -n "$runs" ] && limit=(-runs="$runs")
  log="$build/$t.log"
  echo "== fuzz: $t (${runs:+$runs runs}${runs:-$time_s s})"
  if "$build/bin/$t" "${limit[@]}" -rss_limit_mb=2048 -timeout=10 -print_final_stats=1 \
      -artifact_prefix="$build/crashes/$t-" "$corpus" "$build/seeds/$kind" > "$log" 2>&1; then
    result=ok
  else
    result=FAILED status=1
    tail -40 "$log"
  fi
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | tail -1 | awk '{print $2}')
  rate=$(grep -o 'stat::average_exec_per_sec: *[0-9]*' "$log" | tail -1 | awk '{print $2}')
  echo "fuzz: $t executions ${execs:-?} (${rate:-?}/s), corpus $(ls "$corpus" | wc -l) files: $result"
done
exit $status
