#!/usr/bin/env bash
# Checks the dependency rules of ARCHITECTURE.md over `cargo tree` (normal dependencies only:
# tests and benches may use anything). Exits non-zero naming every violation.
set -euo pipefail
cd "$(dirname "$0")/.."

fail=0
estimators=(calib-imu calib-sphere calib-multilidar calib-perspective)

# deps CRATE -> every package in its normal dependency tree, one name per line.
deps() {
  cargo tree -q -p "$1" -e normal --prefix none --format '{p}' 2>/dev/null | awk '{print $1}' | sort -u | grep -vx "$1" || true
}
direct() {
  cargo tree -q -p "$1" -e normal --depth 1 --prefix none --format '{p}' 2>/dev/null | awk '{print $1}' | sort -u | grep -vx "$1" || true
}
forbid() { # crate, forbidden...
  local crate=$1; shift
  if ! cargo tree -q -p "$crate" -e normal --depth 0 >/dev/null 2>&1; then
    echo "check-deps: skipping $crate (not in the workspace yet)"; return
  fi
  local have; have=$(deps "$crate")
  for f in "$@"; do
    if grep -qx "$f" <<<"$have"; then
      echo "VIOLATION: $crate depends on $f"; fail=1
    fi
  done
}

forbid calib-core calib-msgs mcap tokio ros2-client image calib-bag
for e in "${estimators[@]}"; do
  others=()
  for o in "${estimators[@]}"; do [ "$o" != "$e" ] && others+=("$o"); done
  forbid "$e" tokio ros2-client mcap calib-msgs calib-bag "${others[@]}"
done
forbid calib-convert tokio ros2-client
forbid calib-bag ros2-client "${estimators[@]}" tokio

# calib-msgs is a leaf: serde and serde_bytes only.
extra=$(direct calib-msgs | grep -vxE 'serde|serde_bytes' || true)
if [ -n "$extra" ]; then
  echo "VIOLATION: calib-msgs has direct dependencies other than serde/serde_bytes: $extra"; fail=1
fi

if [ $fail -ne 0 ]; then echo "dependency rules: FAILED"; exit 1; fi
echo "dependency rules: OK"
