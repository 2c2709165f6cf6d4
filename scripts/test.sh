#!/usr/bin/env bash
# The project's test command (README): the whole workspace, test profile (optimised).
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || bash .ci/setup-venv.sh
export ARBICALIB_PYTHON="${ARBICALIB_PYTHON:-$PWD/.venv/bin/python}"
# DDS tests run in a loopback-only network namespace; here they must run, not skip.
export ARBICALIB_REQUIRE_DDS="${ARBICALIB_REQUIRE_DDS:-1}"
cargo test --workspace --no-fail-fast "$@"
