#!/bin/bash
# INSIDE a loopback-only netns:
#   unshare -n bash scripts/dds/netns_live_node.sh <node bin> <calib bin> <bag> <outdir> <python> \
#       <play rate> <peer args (one word, comma separated)> [node args...]
# A calibrator node runs LIVE; an rclpy peer (live_node_peer.py) watches its outputs and serves
# what a robot would (e.g. a camera driver's set_camera_info); the bag is replayed into the node
# with `calib play` (recorded QoS, /clock); then the peer calls ~/solve and reads the latched
# outputs late, a Cyclone DDS reader joins late for /tf_static, and SIGINT makes the node write
# its results (compared by the caller with --bag on the same bag).
set -u
NODE=$1; CALIB=$2; BAG=$3; OUT=$4; PY=$5; RATE=$6; PEER=$7; shift 7
HERE=$(cd "$(dirname "$0")" && pwd)
case $PY in */*) PY=$(cd "$(dirname "$PY")" && pwd)/$(basename "$PY");; esac
ip link set lo up
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST RUST_LOG=${RUST_LOG:-info,rustdds=error,ros2_client=error} \
  "$NODE" --output-dir "$OUT" "$@" > "$OUT.node.log" 2>&1 &
NODE_PID=$!
rm -f "$OUT.played"
timeout 300 env -u ROS_AUTOMATIC_DISCOVERY_RANGE "$PY" "$HERE/live_node_peer.py" "$PEER" "$OUT.played" &
PEER_PID=$!
sleep 2
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST timeout 200 "$CALIB" play "$BAG" --rate "$RATE" 2>&1 \
  | grep -v "leave_multicast\|Cannot notify" | tail -3
echo "PLAY_EXIT ${PIPESTATUS[0]}"
touch "$OUT.played"
wait $PEER_PID; echo "PEER_EXIT $?"
case ",$PEER," in *,tf_static,*)
  (cd "$HERE" && CYCLONEDDS_URI=file://$HERE/cyclone_localhost.xml timeout 40 "$PY" cyclone_tf_static.py 10);;
esac
kill -INT $NODE_PID
# The final solve is bounded; a node still running 150 s after SIGINT is hung: say so, with its
# log, instead of leaving the caller's timeout to kill everything silently.
for _ in $(seq 1500); do kill -0 $NODE_PID 2>/dev/null || break; sleep 0.1; done
if kill -0 $NODE_PID 2>/dev/null; then
  echo "NODE_HUNG: still running 150 s after SIGINT"; kill -KILL $NODE_PID
fi
wait $NODE_PID; echo "NODE_EXIT $?"
grep -v "leave_multicast\|Cannot notify" "$OUT.node.log" | tail -25
