# Gravity of one camera view, as estimated by the perspective-field calibrator.

# Stamp of the image the view came from.
builtin_interfaces/Time stamp
# Unit vector of gravity ("down") in the camera optical frame (x right, y down, z forward).
geometry_msgs/Vector3 gravity
# Covariance of the gravity unit vector (row-major 3x3, rank 2), unitless.
float64[9] gravity_covariance
# Camera roll and pitch relative to gravity, rad, and their standard deviations, rad.
float64 roll
float64 pitch
float64 roll_std
float64 pitch_std
# True when the view took part in the final solve; otherwise rejection_reason says why.
bool used
string rejection_reason
