"""Late-joining Cyclone DDS reader of /tf_static (rt/tf_static, tf2_msgs::msg::dds_::TFMessage_).
Prints `CHECK cyclone_tf_static ok|FAIL <frames>`."""
import sys, time
from cyclonedds.domain import DomainParticipant
from cyclonedds.topic import Topic
from cyclonedds.sub import DataReader
from cyclonedds.core import Qos, Policy
from cyclonedds.util import duration
from ros_types_cyclone import TFMessage
dp = DomainParticipant(0)
tp = Topic(dp, "rt/tf_static", TFMessage)
qos = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.Durability.TransientLocal, Policy.History.KeepLast(1))
r = DataReader(dp, tp, qos=qos)
t0 = time.time(); got = []
while not got and time.time() - t0 < float(sys.argv[1] if len(sys.argv) > 1 else 15):
    got = r.take(N=10); time.sleep(0.05)
frames = [(t.header.frame_id, t.child_frame_id) for m in got for t in m.transforms]
print(f"CHECK cyclone_tf_static {'ok' if frames else 'FAIL'} {frames} after {time.time()-t0:.2f}s", flush=True)
