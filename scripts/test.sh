#!/usr/bin/env bash
# The project's test command (README): the whole workspace, test profile (optimised).
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || bash .ci/setup-venv.sh
export ARBICALIB_PYTHON="${ARBICALIB_PYTHON:-$PWD/.venv/bin/python}"
cargo test --workspace --no-fail-fast "$@"
