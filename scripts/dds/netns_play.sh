#!/bin/bash
# INSIDE a loopback-only netns:
#   unshare -n bash scripts/dds/netns_play.sh <node bin> <calib bin> <bag> <outdir> [python]
# Our node runs live; the bag is replayed into it with `calib play` (recorded QoS, /clock);
# then a Cyclone DDS reader joins late and must still receive /tf_static; then SIGINT makes the
# node write its results (compared by the caller with --bag on the same bag).
set -u
NODE=$1; CALIB=$2; BAG=$3; OUT=$4; PY=${5:-python3}
HERE=$(cd "$(dirname "$0")" && pwd)
ip link set lo up
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
"$NODE" --output-dir "$OUT" --ros-args -p use_sim_time:=true > "$OUT.node.log" 2>&1 &
NODE_PID=$!
timeout 60 "$CALIB" play "$BAG" --rate 1.0 2>&1 | grep -v "leave_multicast\|Cannot notify"
sleep 1
(cd "$HERE" && CYCLONEDDS_URI=file://$HERE/cyclone_localhost.xml timeout 40 "$PY" cyclone_tf_static.py 20)
kill -INT $NODE_PID; wait $NODE_PID; echo "NODE_EXIT $?"
grep -v "leave_multicast\|Cannot notify" "$OUT.node.log" | tail -15
