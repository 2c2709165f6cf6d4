# A rigid transform between two sensor frames, with its quality.
#
# Direction: transform.header.frame_id is the parent frame A, transform.child_frame_id the child
# frame B, and the transform maps a point expressed in B into A (p_A = A_from_B * p_B), exactly as
# on /tf and /tf_static. For the sphere calibrator A is the camera optical frame and B the LiDAR
# frame (camera_from_lidar).

std_msgs/Header header
geometry_msgs/TransformStamped transform
# Covariance of the transform, row-major 6x6, over the perturbation [x y z rx ry rz] applied on the
# left in the parent frame: A_from_B' = Exp([rho; phi]) * A_from_B, in m^2, m*rad and rad^2.
float64[36] covariance
# For each of the 6 directions above: true when the data determined it, false when it was held at
# its prior (e.g. unobservable on a straight drive).
bool[6] observable
# Residual RMS of the final solve, in residual_unit (e.g. "px", "m").
float64 residual_rms
string residual_unit
uint32 observations_used
uint32 observations_rejected
# One entry per rejected observation (or per reason with a count): a reason a person can act on.
string[] rejection_reasons
# Estimation method, e.g. "sphere-target", "gmm-joint-registration".
string method
# Why the solver stopped and other notes on quality.
string termination
string[] notes
Provenance provenance
