#!/usr/bin/env bash
# Creates .venv with the Python peers the tests run against (independent rosbag2 / MCAP / CDR
# implementations, and a real ROS 2 node on Fast DDS plus Cyclone DDS). Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/pip install -q --disable-pip-version-check -r .ci/requirements.txt
