# Accelerometer and magnetometer calibration of one IMU, with its quality.
#
# Model: calibrated = gain * (raw - bias), per sensor, gains row-major 3x3. The accelerometer is
# calibrated in the IMU (accelerometer) frame, in m/s^2 with the ROS specific-force sign (+9.81 up
# when level). The calibrated magnetometer reading is expressed in the accelerometer frame:
# mag_cal = accel_from_mag * mag_gain * (raw_mag - mag_bias), in tesla.

std_msgs/Header header
float64[9] accel_gain
float64[3] accel_bias
float64[9] mag_gain
float64[3] mag_bias
# Rotation that takes magnetometer axes into accelerometer axes.
geometry_msgs/Quaternion accel_from_mag
# Magnetic dip (inclination) angle, rad, positive when the field points below the horizon.
float64 magnetic_dip
float64 magnetic_dip_std
# Magnitude of the local field (tesla) and of gravity (m/s^2) that the gains were scaled to.
float64 field_norm
float64 gravity_norm
# White-noise covariances of the calibrated readings, row-major 3x3 (m^2/s^4 and tesla^2).
float64[9] accel_noise_covariance
float64[9] mag_noise_covariance
# Every estimated parameter, its name and standard deviation, in the parameters' own units.
string[] parameter_names
float64[] parameter_values
float64[] parameter_std
# RMS residuals of the static sets after calibration (m/s^2 and tesla) and of the angle between
# field and gravity (rad).
float64 accel_residual_rms
float64 mag_residual_rms
float64 dip_residual_rms
uint32 sets_used
uint32 sets_rejected
string termination
string[] notes
Provenance provenance
