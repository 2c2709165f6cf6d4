//! Perspective fields (Jin et al. 2023) of any camera model, exact: the up vector is the image
//! of an infinitesimal motion along the world up direction, `v = J_π(X)·u`, and the latitude
//! is `asin(b·u)` with `b` the unit bearing of the pixel.
use nalgebra::{Vector2, Vector3};

use super::CameraModel;

/// Dense perspective fields of one view, row major, `width x height` entries each (the
/// input of the perspective-field calibrator and the output of the synthetic generator).
#[derive(Debug, Clone, PartialEq)]
pub struct PerspectiveFields {
    /// Field width (pixels of the field grid).
    pub width: usize,
    /// Field height.
    pub height: usize,
    /// Up direction in the image (x right, y down); need not be unit length.
    pub up: Vec<[f32; 2]>,
    /// Latitude of each pixel's ray, radians.
    pub latitude: Vec<f32>,
    /// Confidence of the up field in [0, 1] (0 ignores the pixel).
    pub up_confidence: Vec<f32>,
    /// Confidence of the latitude field in [0, 1]; all zero for an up-only field.
    pub latitude_confidence: Vec<f32>,
}

/// Fields at one pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldSample {
    /// Unit up direction in pixel coordinates (x right, y down).
    pub up: Vector2<f64>,
    /// Latitude of the pixel's ray above the horizontal plane, radians.
    pub latitude: f64,
    /// Norm of the unnormalised up vector in pixels per unit motion along `up` at unit depth
    /// (small near the images of the zenith and nadir, where `up` is undefined).
    pub up_norm: f64,
}

/// Up vector and latitude at pixel `px` for the unit up direction `up_in_camera` (optical
/// frame; physical gravity is `-up_in_camera`). `None` outside the model's domain or at the
/// image of the zenith / nadir (up-vector norm below `1e-9` px).
pub fn field_at<C: CameraModel + ?Sized>(
    camera: &C,
    px: &Vector2<f64>,
    up_in_camera: &Vector3<f64>,
) -> Option<FieldSample> {
    let b = camera.lift(px)?;
    let j = camera.project_with_jacobians(&b)?;
    let v = j.d_point * up_in_camera;
    let n = v.norm();
    (n > 1e-9).then(|| FieldSample { up: v / n, latitude: b.dot(up_in_camera).clamp(-1.0, 1.0).asin(), up_norm: n })
}

/// Unit up direction in the optical frame of roll and pitch (GeoCalib / PerspectiveFields
/// convention: `R = R_z(roll)·R_x(pitch)·R_y(yaw)`, world y down):
/// `u = (−sin r cos p, −cos r cos p, sin p)`. Positive pitch looks up.
pub fn up_from_roll_pitch(roll: f64, pitch: f64) -> Vector3<f64> {
    Vector3::new(-roll.sin() * pitch.cos(), -roll.cos() * pitch.cos(), pitch.sin())
}

/// Inverse of [`up_from_roll_pitch`]: `(roll, pitch)` in radians of a unit up direction.
pub fn roll_pitch_from_up(up: &Vector3<f64>) -> (f64, f64) {
    let u = up.normalize();
    ((-u.x).atan2(-u.y), u.z.clamp(-1.0, 1.0).asin())
}
