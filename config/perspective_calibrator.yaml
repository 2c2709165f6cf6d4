# perspective_calibrator: focal length, distortion and per-view gravity from ordinary images.
# Remap the inputs, e.g.  -r image:=/camera/image_raw -r image/compressed:=/camera/image_raw/compressed
#                         -r camera_info:=/camera/camera_info
perspective_calibrator:
  ros__parameters:
    field_source: classical        # classical | external (fields/up 32FC2, fields/latitude 32FC1, confidences 32FC1)
    model: pinhole                 # pinhole | simple_radial | division | ucm
    field_scale: 4                 # classical: field = image / 4
    external_field_scale: 8.0      # external: full-resolution px per field px
    external_confidences: true
    image_width: 0                 # 0: from camera_info / the image / the fields
    image_height: 0
    use_camera_info_principal_point: true
    min_frame_interval_s: 0.2      # at most 5 frames/s through the extractor
    max_keyframes: 30
    min_views: 3
    min_keyframes: 5
    min_pitch_span_deg: 20.0
    info_gain_threshold: 0.01
    bin_deg: 10.0
    focal_prior_px: 0.0            # 0: no prior
    focal_prior_sigma_px: 50.0
    imu_gravity_sigma_deg: 1.0
    imu_max_dt_s: 0.05
    camera_from_imu_xyzw: [0.0, 0.0, 0.0, 1.0]
    camera_name: camera
    publish_overlay: true
    # a camera driver's SetCameraInfo service to store the result in (live only; empty: never)
    set_camera_info_service: ""
    set_camera_info_when: converged
    seed: 1
