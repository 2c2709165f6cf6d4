# How far a calibrator is, published on ~/progress at about 1 Hz.

std_msgs/Header header
# Coverage measures, each a fraction in [0, 1] (e.g. "gravity_directions", "image_quadrants").
string[] coverage_names
float64[] coverage_fractions
# Samples (messages, sets, scenes or views, see sample_unit) accepted and rejected so far.
string sample_unit
uint32 samples_accepted
uint32 samples_rejected
# Rejection reasons and how often each occurred (same length).
string[] rejection_reasons
uint32[] rejection_counts
# True when the data is enough for a solve.
bool ready
# Human-readable status line, e.g. "12/24 sets; tilt the IMU nose down".
string status
