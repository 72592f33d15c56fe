#!/usr/bin/env bash
# Configures and builds omnid into build/ (or $OMNID_BUILD_DIR). Safe to rerun: incremental.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${OMNID_BUILD_DIR:-$root/build}"
jobs="${OMNID_JOBS:-$(nproc)}"
mkdir -p "$build"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE="${CMAKE_BUILD_TYPE:-Release}" -DOMNID_WERROR=ON > "$build/configure.log" 2>&1 \
  || { cat "$build/configure.log"; exit 1; }
cmake --build "$build" -j "$jobs"
