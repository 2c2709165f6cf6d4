"""Real ROS 2 peer (rclpy, rmw_fastrtps_cpp) for example_calibrator, run inside a loopback-only
network namespace by netns_rclpy.sh.

Publishes still-IMU data on /imu/data_raw (reliable publisher -> our best-effort subscription)
plus malformed messages (NaN Imu, time going backwards, Image shorter than height*step,
PointCloud2 without z), lists and sets the node's parameters, and subscribes LATE (after the
result was published) to the latched result and /tf_static-free result topic.
Prints lines `CHECK <name> <ok|FAIL> ...` that the Rust test asserts on."""
import math, sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy, HistoryPolicy
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import Imu, Image, PointCloud2, PointField
from std_msgs.msg import String
from std_srvs.srv import Trigger

NODE, NS = "example_calibrator", "/"
N = int(sys.argv[1]) if len(sys.argv) > 1 else 400
rclpy.init()
node = rclpy.create_node("rclpy_peer")

def spin_until(pred, timeout):
    t0 = time.time()
    while not pred() and time.time() - t0 < timeout:
        rclpy.spin_once(node, timeout_sec=0.05)
    return pred()

def check(name, ok, detail=""):
    print(f"CHECK {name} {'ok' if ok else 'FAIL'} {detail}", flush=True)

ok = spin_until(lambda: (NODE, NS) in node.get_node_names_and_namespaces(), 20)
check("graph_visible", ok)

# A publisher of the wrong type on the node's required input: the node's diagnostics must name
# the mismatch (not just stay silent).
from diagnostic_msgs.msg import DiagnosticArray
wrong = node.create_publisher(String, "/imu/data_raw", 10)
early = []
dsub = node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: early.extend(s.message for s in m.status), 10)
ok = spin_until(lambda: any("offers type" in m for m in early), 15)
check("type_mismatch_reported", ok, repr([m for m in early if "offers type" in m][:1] or early[-1:]))
node.destroy_publisher(wrong); node.destroy_subscription(dsub)
pub = node.create_publisher(Imu, "/imu/data_raw", QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
img_pub = node.create_publisher(Image, "/camera/image_raw", 10)
pc_pub = node.create_publisher(PointCloud2, "/points", 10)
ok = spin_until(lambda: pub.get_subscription_count() > 0 and img_pub.get_subscription_count() > 0, 20)
check("matched", ok)
time.sleep(0.5)

# Parameters: list, get, set (in range: accepted; out of range: refused).
pc = AsyncParameterClient(node, f"/{NODE}")
check("param_services", pc.wait_for_services(timeout_sec=10.0))
def call(fut):
    rclpy.spin_until_future_complete(node, fut, timeout_sec=5.0)
    return fut.result() if fut.done() else None
r = call(pc.list_parameters())
names = sorted(r.result.names) if r else []
check("param_list", "min_samples" in names and "use_sim_time" in names, str(names))
r = call(pc.get_parameters(["min_samples"]))
check("param_get", r is not None and r.values[0].integer_value == 300, str(r.values[0].integer_value if r else None))
r = call(pc.set_parameters([Parameter("still_gyro_threshold_rad_s", value=0.25)]))
check("param_set", r is not None and r.results[0].successful, str(r.results[0].reason if r else None))
r = call(pc.set_parameters([Parameter("gravity_m_s2", value=20.0)]))
check("param_set_out_of_range_refused", r is not None and not r.results[0].successful, str(r.results[0].reason if r else None))

# The solve service before any data: answered, with the reason there is no result.
solve = node.create_client(Trigger, f"/{NODE}/solve")
check("solve_service", solve.wait_for_service(timeout_sec=10.0))
r = call(solve.call_async(Trigger.Request()))
check("solve_not_ready", r is not None and not r.success and "not ready" in r.message, repr(r.message if r else None))

t0 = node.get_clock().now().nanoseconds
def imu(i, gx=0.01):
    m = Imu()
    ns = t0 + int(i * 5e6)
    m.header.stamp.sec, m.header.stamp.nanosec = ns // 10**9, ns % 10**9
    m.header.frame_id = "imu_link"
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = gx + 0.001 * math.sin(i), -0.02, 0.005
    m.linear_acceleration.x, m.linear_acceleration.z = 0.1, 9.85
    return m
for i in range(N):
    pub.publish(imu(i))
    if i == 50:
        pub.publish(imu(i, gx=float("nan")))
        pub.publish(imu(i - 40))  # time going backwards
        im = Image(); im.height, im.width, im.step, im.encoding = 4, 4, 4, "mono8"; im.data = bytes(10)
        img_pub.publish(im)
        pcm = PointCloud2(); pcm.height, pcm.width, pcm.point_step, pcm.row_step = 1, 1, 8, 8
        pcm.fields = [PointField(name="x", offset=0, datatype=7, count=1), PointField(name="y", offset=4, datatype=7, count=1)]
        pcm.data = bytes(8)
        pc_pub.publish(pcm)
    rclpy.spin_once(node, timeout_sec=0.004)
print(f"peer: published {N} imu", flush=True)

# Well-formed point clouds (x, y, z, intensity float32; 2000 points each) from rclpy: the node
# decodes and counts them (reported in the result's notes after the next solve).
import struct
def cloud(k):
    m = PointCloud2()
    m.header.frame_id = "lidar"
    ns = t0 + int((N + k) * 5e6)
    m.header.stamp.sec, m.header.stamp.nanosec = ns // 10**9, ns % 10**9
    m.height, m.width, m.point_step = 1, 2000, 16
    m.row_step, m.is_dense = 16 * 2000, True
    m.fields = [PointField(name=n, offset=4 * i, datatype=7, count=1) for i, n in enumerate(["x", "y", "z", "intensity"])]
    m.data = b"".join(struct.pack("<4f", math.cos(i * 0.01) * 5, math.sin(i * 0.01) * 5, 0.1 * k, 1.0) for i in range(2000))
    return m
for k in range(3):
    pc_pub.publish(cloud(k))
    rclpy.spin_once(node, timeout_sec=0.05)
time.sleep(1.0)
r = call(solve.call_async(Trigger.Request()))
check("solve_service_result", r is not None and r.success and len(r.message) > 0, repr(r.message if r else None))
time.sleep(1.0)

# Late joiner: the result was published during the stream above. arbicalib_msgs has no Python
# wheel, so the check uses the node's standard-typed latched output ~/gyro_bias
# (geometry_msgs/Vector3Stamped, published with the result), and the graph's QoS of ~/result.
from geometry_msgs.msg import Vector3Stamped
from diagnostic_msgs.msg import DiagnosticArray
latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)
bias = []
node.create_subscription(Vector3Stamped, f"/{NODE}/gyro_bias", lambda m: bias.append(m), latched)
ok = spin_until(lambda: bias, 10)
check("late_joiner_latched", ok and abs(bias[0].vector.x - 0.01) < 1e-3, f"x={bias[0].vector.x if bias else None}")
diags = []
node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diags.append(m), 10)
spin_until(lambda: diags, 5)
msg = diags[-1].status[0].message if diags else ""
check("diagnostics", bool(diags), f"level={diags[-1].status[0].level if diags else None} msg={msg}")
pubs = node.get_publishers_info_by_topic(f"/{NODE}/result")
check("result_publisher_latched", any(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs),
      str([(p.node_name, str(p.qos_profile.durability)) for p in pubs]))
node.destroy_node(); rclpy.shutdown()
