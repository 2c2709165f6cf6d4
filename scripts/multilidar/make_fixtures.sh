#!/usr/bin/env bash
# Re-creates the multilidar fixture bags in bags/ (deterministic in the seed).
set -euo pipefail
cd "$(dirname "$0")/../.."
CALIB=${CALIB:-target/debug/calib}
"$CALIB" synth multilidar-curve -o bags/multilidar_curve.mcap --seed 12
ls -l bags/multilidar_curve.mcap
