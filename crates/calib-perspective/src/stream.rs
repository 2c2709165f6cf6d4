//! Streaming / keyframe calibration (spec §7). Not yet written.
