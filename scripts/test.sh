#!/usr/bin/env bash
# The test command: installs what is missing, builds with warnings as errors, runs every C++ test
# (ctest) and then every Python test (pytest, Debian's /usr/bin/python3). Fails on any failure.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
export OMNID_BUILD_DIR="${OMNID_BUILD_DIR:-$root/build}"

echo "== install dependencies"
bash scripts/install-deps.sh
echo "== format (clang-format --check)"
bash scripts/format.sh --check
echo "== code shape (functions <= 60 lines, files <= 600 in server/ plugins/ clients/)"
/usr/bin/python3 scripts/code-shape.py
echo "== build ($OMNID_BUILD_DIR)"
bash scripts/build.sh
echo "== ctest"
ctest --test-dir "$OMNID_BUILD_DIR" --output-on-failure -j "$(nproc)" --timeout 600
echo "== pytest"
PYTHONDONTWRITEBYTECODE=1 /usr/bin/python3 -m pytest -q -p no:cacheprovider tests/python
# The fuzz targets for a short time each and the unit tests under ASan + UBSan (build-fuzz/, clang;
# docs/hardening.md). OMNID_FUZZ_S=0 skips this step.
if [ "${OMNID_FUZZ_S:-20}" != 0 ]; then
  echo "== fuzz + sanitizers (${OMNID_FUZZ_S:-20} s a target)"
  bash scripts/fuzz.sh --time "${OMNID_FUZZ_S:-20}" --unit-tests
fi
