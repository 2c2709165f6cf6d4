"""Real ROS 2 peer (rclpy on Fast DDS) for a calibrator node running live, started by
netns_live_node.sh inside a loopback-only network namespace.

argv[1]: comma-separated items
  node=NAME                 the node to watch (graph, ~/solve service)
  count=TOPIC:TYPE          count messages on a stream the node publishes (e.g. corrected IMU)
  latched=TOPIC:TYPE        join late after the solve and read a latched output
  serve=SERVICE             act as a camera driver: serve sensor_msgs/srv/SetCameraInfo
  tf_static                 (for netns_live_node.sh: read /tf_static with Cyclone DDS afterwards)
argv[2]: a file whose appearance means the bag has been played.
TYPE is a sensor_msgs message name (Imu, MagneticField, CameraInfo, Image).
Prints `CHECK <name> <ok|FAIL> <detail>` lines for the Rust test."""
import os, sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy
import sensor_msgs.msg as sm
from sensor_msgs.srv import SetCameraInfo
from std_srvs.srv import Trigger

items = [(kv.split("=", 1) + [""])[:2] for kv in sys.argv[1].split(",") if kv]
played = sys.argv[2]
NODE = next(v for k, v in items if k == "node")
rclpy.init()
node = rclpy.create_node("live_node_peer")

def check(name, ok, detail=""):
    print(f"CHECK {name} {'ok' if ok else 'FAIL'} {detail}", flush=True)

def spin_until(pred, timeout):
    t0 = time.time()
    while not pred() and time.time() - t0 < timeout:
        rclpy.spin_once(node, timeout_sec=0.05)
    return pred()

def describe(m):
    if isinstance(m, sm.CameraInfo):
        return f"{m.width}x{m.height} fx={m.k[0]:.3f} model={m.distortion_model} frame={m.header.frame_id}"
    if isinstance(m, sm.Image):
        return f"{m.width}x{m.height} {m.encoding} bytes={len(m.data)}"
    return type(m).__name__

counts, subs = {}, []
for k, v in items:
    if k == "count":
        topic, ty = v.split(":")
        counts[topic] = 0
        def cb(m, t=topic):
            counts[t] += 1
        subs.append(node.create_subscription(getattr(sm, ty), topic, cb, QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)))

requests = []
servers = []
for k, v in items:
    if k == "serve":
        def handle(req, resp):
            requests.append(req.camera_info)
            resp.success = True
            resp.status_message = "stored by live_node_peer"
            return resp
        servers.append(node.create_service(SetCameraInfo, v, handle))

check("graph_visible", spin_until(lambda: NODE in [n for n, _ in node.get_node_names_and_namespaces()], 30))
spin_until(lambda: os.path.exists(played), 260)
check("bag_played", os.path.exists(played))
spin_until(lambda: False, 1.0)

cli = node.create_client(Trigger, f"/{NODE}/solve")
ok = cli.wait_for_service(timeout_sec=10.0)
resp = None
if ok:
    fut = cli.call_async(Trigger.Request())
    rclpy.spin_until_future_complete(node, fut, timeout_sec=120.0)
    resp = fut.result() if fut.done() else None
check("solve_service", bool(resp and resp.success), repr(resp.message[:300]) if resp else "no answer")

for k, v in items:
    if k == "latched":
        topic, ty = v.split(":")
        got = []
        q = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        s = node.create_subscription(getattr(sm, ty), topic, lambda m: got.append(m), q)
        spin_until(lambda: got, 15)
        check(f"latched {topic}", bool(got), describe(got[-1]) if got else "nothing received")
        node.destroy_subscription(s)

for topic, n in counts.items():
    check(f"count {topic}", n > 0, f"{n} messages")

if servers:
    # The call for the solve just requested follows its answer (discovery wait + 0.3 s).
    n_before = len(requests)
    spin_until(lambda: len(requests) > n_before, 20)
    spin_until(lambda: False, 1.0)
    check("set_camera_info_called", bool(requests), describe(requests[-1]) if requests else "never called")

node.destroy_node()
rclpy.shutdown()
