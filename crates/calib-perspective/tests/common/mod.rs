//! Shared helpers of the integration tests.
#![allow(dead_code)]
use calib_perspective::{FieldObservation, PerspectiveFields};
use calib_synth::perspective::FieldNoise;

pub const IMAGE_W: u32 = 640;
pub const IMAGE_H: u32 = 480;

pub fn obs(f: &PerspectiveFields) -> FieldObservation {
    FieldObservation::new(IMAGE_W, IMAGE_H, f.clone())
}

/// The acceptance noise of the issue: 1° on both fields, 10 % outliers.
pub fn acceptance_noise() -> FieldNoise {
    FieldNoise { up_sigma_rad: 1f64.to_radians(), latitude_sigma_rad: 1f64.to_radians(), outlier_fraction: 0.1 }
}

pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}
