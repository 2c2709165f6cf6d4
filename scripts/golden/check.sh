#!/usr/bin/env bash
# Regenerate the golden CDR files with rosbags into a temporary folder and fail if they differ
# from the committed ones in tests/golden/cdr/ (CI runs this; so can you after editing msgs/).
set -euo pipefail
repo="$(cd "$(dirname "$0")/../.." && pwd)"
py="${ARBICALIB_PYTHON:-$repo/.venv/bin/python}"
if [ ! -x "$py" ]; then
    echo "error: no Python at $py; run .ci/setup-venv.sh (or set ARBICALIB_PYTHON)" >&2
    exit 2
fi
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
"$py" -W error "$repo/scripts/golden/gen_cdr_golden.py" "$tmp/cdr" >/dev/null
if ! diff -r "$repo/tests/golden/cdr" "$tmp/cdr"; then
    echo "error: tests/golden/cdr differs from what scripts/golden/gen_cdr_golden.py produces now;" >&2
    echo "       regenerate with: $py scripts/golden/gen_cdr_golden.py tests/golden/cdr" >&2
    exit 1
fi
echo "golden CDR files match rosbags ($(ls "$tmp/cdr" | wc -l) files)"
