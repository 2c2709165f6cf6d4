# imu_calibrator: magnetometer + accelerometer calibration from static (or hand-held) poses.
# Every parameter with its default. Units are in the names (SI: m/s^2, tesla, rad/s, s, deg).
/**:
  ros__parameters:
    robot_id: ""
    fleet_id: ""
imu_calibrator:
  ros__parameters:
    # static-set detector: still (resting on a surface), hand_held (tremor tolerated), custom
    detection_preset: still
    # used only with detection_preset: custom (defaults = the "still" preset)
    detection_window_s: 0.5
    detection_accel_still_std_m_s2: 0.1
    detection_mag_still_std_t: 2.0e-6
    detection_gyro_still_rad_s: 0.03
    detection_accel_drift_m_s2: 0.2
    detection_mag_drift_t: 2.0e-6
    detection_min_set_s: 1.0
    detection_trim_s: 0.2
    detection_min_samples_per_set: 10
    # local gravity for the corrected specific force
    gravity_m_s2: 9.80665
    # local field intensity (WMM/IGRF) for the corrected field; 0.0 = geometric mean of the gain
    field_norm_t: 0.0
    # readings with an axis at or beyond these are rejected as saturated
    accel_saturation_m_s2: 156.9064
    mag_saturation_t: 0.01
    gyro_saturation_rad_s: 40.0
    # observability / ready gate
    min_sets: 9
    ready_min_sets: 12
    min_gravity_spread_deg: 40.0
    min_gravity_planarity: 0.02
    min_field_spread_deg: 30.0
    coverage_level: 0
    ready_min_gravity_cells: 6
    # dip: estimated, or fixed from a field model (inclination positive below the horizon)
    estimate_dip: true
    fixed_inclination_deg: 60.0
    # hold the accelerometer fixed (raw = gain * unit_gravity + bias, row-major, upper-triangular)
    trust_accel: false
    trusted_accel_gain: [9.80665, 0.0, 0.0, 0.0, 9.80665, 0.0, 0.0, 0.0, 9.80665]
    trusted_accel_bias: [0.0, 0.0, 0.0]
    # solver
    noise_model: full
    max_sweeps: 200
    sweep_rel_tol: 1.0e-12
    joint_lm: true
    outlier_probability: 1.0e-4
    max_outliers: 3
    # a pause longer than this (s) in either stream is counted; a stream ending earlier is "stopped"
    max_stream_gap_s: 1.0
    # magnetometer ellipsoid also from every sample between the static sets (own direction each)
    mag_free_samples: true
    max_free_mag_samples: 20000
    # outputs
    publish_corrected: true
    write_report_png: true
