//! Camera models shared by every calibrator (pinhole, simple radial, division, UCM and the
//! CameraInfo models plumb_bob, rational_polynomial, equidistant).
//!
//! Pixel coordinates: (u, v) with the origin at the centre of the top-left pixel, u to the
//! right, v down. Points are in the camera optical frame (x right, y down, z forward).
use nalgebra::{Vector2, Vector3};

/// What every camera model offers. Implementations live in the submodules of this module.
pub trait CameraModel {
    /// Pixel of a point in the optical frame; `None` when the point cannot be imaged
    /// (behind the camera, outside the model's valid domain).
    fn project(&self, p_cam: &Vector3<f64>) -> Option<Vector2<f64>>;
    /// Unit bearing (optical frame) of a pixel; `None` outside the model's valid domain.
    fn lift(&self, px: &Vector2<f64>) -> Option<Vector3<f64>>;
}
