# Where a calibration result came from. Shared by every arbicalib result message.

uint8 SOURCE_LIVE=0
uint8 SOURCE_BAG=1

# Robot and fleet identifiers (parameters robot_id / fleet_id of the node; empty when unset).
string robot_id
string fleet_id
# Node that produced the result (fully qualified name, e.g. /robot7/imu_calibrator).
string node_name
# SOURCE_LIVE (DDS subscriptions) or SOURCE_BAG (read from a rosbag2 file).
uint8 source
# Path of the bag when source == SOURCE_BAG, empty otherwise.
string bag_path
# Header stamps of the first and last observation used by the solve.
builtin_interfaces/Time data_start
builtin_interfaces/Time data_end
# Software that produced the result, e.g. "arbicalib 0.1.0".
string software_version
# Wall-clock time at which the solve finished.
builtin_interfaces/Time solve_time
