#!/usr/bin/env bash
# Formats the project's C and C++ sources with clang-format (.clang-format at the root).
#   scripts/format.sh           # rewrite files in place
#   scripts/format.sh --check   # list files that are not formatted and exit 1 (scripts/test.sh runs this)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
mode="${1:-}"
mapfile -t files < <(git ls-files --cached --others --exclude-standard -- '*.cc' '*.h' '*.hpp' '*.c' | grep -v '^build')
[ ${#files[@]} -eq 0 ] && exit 0
if [ "$mode" = "--check" ]; then
  bad=()
  for f in "${files[@]}"; do
    [ -f "$f" ] || continue
    if ! clang-format --style=file "$f" | cmp -s - "$f"; then bad+=("$f"); fi
  done
  if [ ${#bad[@]} -gt 0 ]; then
    echo "format: ${#bad[@]} files are not clang-formatted (run scripts/format.sh):" >&2
    printf '  %s\n' "${bad[@]}" >&2
    exit 1
  fi
  echo "format: ${#files[@]} files clang-formatted"
  exit 0
fi
clang-format --style=file -i "${files[@]}"
