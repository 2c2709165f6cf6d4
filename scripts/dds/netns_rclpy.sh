#!/bin/bash
# Run INSIDE a fresh loopback-only network namespace:
#   unshare -n bash scripts/dds/netns_rclpy.sh <example_calibrator binary> <output dir> [python]
# Our node gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; the rclpy peer runs without it (Fast DDS
# peers did not discover each other with it set, see docs/ROS2.md). Nothing can leave the netns.
set -u
BIN=$1; OUT=$2; PY=${3:-python3}
HERE=$(cd "$(dirname "$0")" && pwd)
ip link set lo up
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST RUST_LOG=${RUST_LOG:-info,rustdds=error,ros2_client=error} \
  "$BIN" --output-dir "$OUT" --ros-args -p min_samples:=300 -p stale_timeout_s:=1.0 > "$OUT.node.log" 2>&1 &
NODE_PID=$!
timeout 90 env -u ROS_AUTOMATIC_DISCOVERY_RANGE "$PY" "$HERE/rclpy_peer.py" 400
kill -INT $NODE_PID
wait $NODE_PID
echo "NODE_EXIT $?"
cat "$OUT.node.log" | grep -v "leave_multicast\|Cannot notify" | tail -30
