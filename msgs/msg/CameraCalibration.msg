# Intrinsics (and per-view gravity) of one camera, with their quality.

std_msgs/Header header
# The calibration as ROS consumers take it. Its distortion model is the closest CameraInfo model
# (plumb_bob, rational_polynomial or equidistant) to the fitted native model; the conversion
# residual is distortion_conversion_rms_px.
sensor_msgs/CameraInfo camera_info
# Native model that was fitted: "pinhole", "simple_radial", "division", "ucm", ...
string camera_model
# Native parameters, their names (e.g. "fx", "fy", "cx", "cy", "k1") and standard deviations,
# in the parameters' own units (pixels for focal lengths and principal point).
float64[] model_params
string[] model_param_names
float64[] model_param_std
# Covariance of model_params, row-major, size n*n.
float64[] intrinsics_covariance
# Vertical field of view, rad, and its standard deviation, rad.
float64 vfov
float64 vfov_std
# RMS over the image of the pixel difference between the native model and camera_info's model.
float64 distortion_conversion_rms_px
# Per-view gravity.
ViewGravity[] views
# Residual statistics of the final solve (units given in residual_unit).
float64 residual_rms
float64 residual_median
string residual_unit
uint32 views_used
uint32 views_rejected
uint32 iterations
# Why the solver stopped, e.g. "converged (relative cost change)".
string termination
# Human-readable notes on quality or observability (e.g. "focal length held at prior: up field only").
string[] notes
Provenance provenance
