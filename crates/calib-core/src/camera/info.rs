//! A closed enum over all models and conversion to / from the fields of a ROS
//! `sensor_msgs/CameraInfo` as plain values (calib-core never sees the message type).
use nalgebra::{Vector2, Vector3};

use super::{
    CameraError, CameraModel, Division, Equidistant, Pinhole, PlumbBob, ProjectionJacobians, RationalPolynomial,
    SimpleRadial, Ucm,
};

/// Any camera model of this module.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Camera {
    /// [`Pinhole`].
    Pinhole(Pinhole),
    /// [`SimpleRadial`].
    SimpleRadial(SimpleRadial),
    /// [`Division`].
    Division(Division),
    /// [`Ucm`].
    Ucm(Ucm),
    /// [`PlumbBob`].
    PlumbBob(PlumbBob),
    /// [`RationalPolynomial`].
    RationalPolynomial(RationalPolynomial),
    /// [`Equidistant`].
    Equidistant(Equidistant),
}

/// The CameraInfo fields that describe the intrinsics.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfoParts {
    /// `distortion_model`.
    pub distortion_model: String,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Row-major camera matrix `K`.
    pub k: [f64; 9],
    /// Distortion coefficients `d`.
    pub d: Vec<f64>,
}

macro_rules! dispatch {
    ($self:expr, $m:ident => $e:expr) => {
        match $self {
            Camera::Pinhole($m) => $e,
            Camera::SimpleRadial($m) => $e,
            Camera::Division($m) => $e,
            Camera::Ucm($m) => $e,
            Camera::PlumbBob($m) => $e,
            Camera::RationalPolynomial($m) => $e,
            Camera::Equidistant($m) => $e,
        }
    };
}

impl CameraModel for Camera {
    fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        dispatch!(self, m => m.project(p))
    }
    fn lift(&self, px: &Vector2<f64>) -> Option<Vector3<f64>> {
        dispatch!(self, m => m.lift(px))
    }
    fn project_with_jacobians(&self, p: &Vector3<f64>) -> Option<ProjectionJacobians> {
        dispatch!(self, m => m.project_with_jacobians(p))
    }
    fn model_name(&self) -> &'static str {
        dispatch!(self, m => m.model_name())
    }
    fn param_names(&self) -> &'static [&'static str] {
        dispatch!(self, m => m.param_names())
    }
    fn params(&self) -> Vec<f64> {
        dispatch!(self, m => m.params())
    }
    fn set_params(&mut self, params: &[f64]) -> Result<(), CameraError> {
        dispatch!(self, m => m.set_params(params))
    }
    fn pinhole(&self) -> Pinhole {
        dispatch!(self, m => m.pinhole())
    }
}

fn pad<const N: usize>(
    model: &'static str,
    expected: &'static str,
    d: &[f64],
    min: usize,
) -> Result<[f64; N], CameraError> {
    if d.len() < min || d.len() > N {
        return Err(CameraError::DistortionCount { model, expected, got: d.len() });
    }
    let mut out = [0.0; N];
    out[..d.len()].copy_from_slice(d);
    Ok(out)
}

fn one(model: &'static str, d: &[f64]) -> Result<f64, CameraError> {
    pad::<1>(model, "1", d, 1).map(|a| a[0])
}

impl Camera {
    /// Model from CameraInfo fields.
    ///
    /// Accepted `distortion_model` strings: the ROS ones `plumb_bob` (d of length 5; 4 is
    /// padded with k3 = 0), `rational_polynomial` (8; 5 is padded), `equidistant` (4), and
    /// this project's `pinhole` (d empty or all zero), `simple_radial`, `division`, `ucm`
    /// (one coefficient each). K must have zero skew and last row (0, 0, 1).
    pub fn from_camera_info_parts(
        model: &str,
        width: u32,
        height: u32,
        k: &[f64; 9],
        d: &[f64],
    ) -> Result<Self, CameraError> {
        if width == 0 || height == 0 {
            return Err(CameraError::BadImageSize { width, height });
        }
        if !k.iter().all(|v| v.is_finite()) {
            return Err(CameraError::BadK { why: "non-finite entry", k: *k });
        }
        if k[1].abs() > 1e-9 * k[0].abs().max(1.0) {
            return Err(CameraError::BadK { why: "non-zero skew K[0][1] is not supported", k: *k });
        }
        if k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || (k[8] - 1.0).abs() > 1e-12 {
            return Err(CameraError::BadK { why: "K must be [[fx,0,cx],[0,fy,cy],[0,0,1]]", k: *k });
        }
        if let Some(&value) = d.iter().find(|v| !v.is_finite()) {
            return Err(CameraError::InvalidParam { name: "d", value, why: "non-finite distortion coefficient" });
        }
        let pin = Pinhole::new(k[0], k[4], k[2], k[5])?;
        Ok(match model {
            "plumb_bob" => Camera::PlumbBob(PlumbBob::new(pin, pad("plumb_bob", "4 or 5", d, 4)?)?),
            "rational_polynomial" => Camera::RationalPolynomial(RationalPolynomial::new(
                pin,
                pad("rational_polynomial", "5 or 8", d, 5).and_then(|a: [f64; 8]| {
                    if d.len() == 5 || d.len() == 8 {
                        Ok(a)
                    } else {
                        Err(CameraError::DistortionCount {
                            model: "rational_polynomial",
                            expected: "5 or 8",
                            got: d.len(),
                        })
                    }
                })?,
            )?),
            "equidistant" => Camera::Equidistant(Equidistant::new(pin, pad("equidistant", "4", d, 4)?)?),
            "pinhole" | "" => {
                if d.iter().any(|&v| v != 0.0) {
                    return Err(CameraError::DistortionCount {
                        model: "pinhole",
                        expected: "0 (or all zero)",
                        got: d.len(),
                    });
                }
                Camera::Pinhole(pin)
            }
            "simple_radial" => Camera::SimpleRadial(SimpleRadial::new(pin, one("simple_radial", d)?)?),
            "division" => Camera::Division(Division::new(pin, one("division", d)?)?),
            "ucm" => Camera::Ucm(Ucm::new(pin, one("ucm", d)?)?),
            other => return Err(CameraError::UnknownModel(other.to_string())),
        })
    }

    /// CameraInfo fields of this model. The pinhole is written as `plumb_bob` with zero `d`
    /// (what ROS tools expect); the non-ROS models keep their own name and one coefficient.
    pub fn to_camera_info_parts(&self, width: u32, height: u32) -> CameraInfoParts {
        let k = self.pinhole().k_matrix();
        let (distortion_model, d) = match self {
            Camera::Pinhole(_) => ("plumb_bob", vec![0.0; 5]),
            Camera::SimpleRadial(m) => ("simple_radial", vec![m.k]),
            Camera::Division(m) => ("division", vec![m.lambda]),
            Camera::Ucm(m) => ("ucm", vec![m.xi]),
            Camera::PlumbBob(m) => ("plumb_bob", m.d().to_vec()),
            Camera::RationalPolynomial(m) => ("rational_polynomial", m.d().to_vec()),
            Camera::Equidistant(m) => ("equidistant", m.d().to_vec()),
        };
        CameraInfoParts { distortion_model: distortion_model.to_string(), width, height, k, d }
    }
}

macro_rules! from_model {
    ($($ty:ident),*) => {$(
        impl From<$ty> for Camera {
            fn from(m: $ty) -> Self {
                Camera::$ty(m)
            }
        }
    )*};
}
from_model!(Pinhole, SimpleRadial, Division, Ucm, PlumbBob, RationalPolynomial, Equidistant);
