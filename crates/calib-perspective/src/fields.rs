//! Input fields and their preparation (validation, masking, pixel geometry).
use nalgebra::Vector3;

use crate::Error;

pub use calib_core::camera::PerspectiveFields;

/// Prior on a view's gravity direction, e.g. from an IMU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GravityPrior {
    /// Direction of physical gravity (pointing down) in the camera optical frame.
    pub gravity_in_camera: Vector3<f64>,
    /// Isotropic standard deviation of that direction, radians.
    pub sigma_rad: f64,
}

/// One view: its fields, the image they describe, and optional side information.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldObservation {
    /// Timestamp of the image, nanoseconds (only carried through to the report).
    pub stamp_ns: i64,
    /// Width of the full-resolution image, pixels.
    pub image_width: u32,
    /// Height of the full-resolution image, pixels.
    pub image_height: u32,
    /// The fields (any resolution that is the image scaled by one factor).
    pub fields: PerspectiveFields,
    /// Optional gravity prior.
    pub gravity_prior: Option<GravityPrior>,
    /// Effective number of independent samples in this view's fields, if the pixels are
    /// correlated (a classical field built from L segments has about L). `None`: every
    /// pixel independent. The covariance is inflated by (used pixels) / this.
    pub effective_samples: Option<f64>,
    /// Lower bound on the σ of this view's own intrinsics evidence `(σ of log f, σ of k)`,
    /// used by the streaming gate and keyframe fusion (not by the batch solve): fields rendered
    /// from a model (the classical extractor) carry model errors (principal point, scene lines
    /// that are not quite orthogonal) that their residuals cannot show. `None`: no floor.
    pub intrinsics_sigma_floor: Option<[f64; 2]>,
    /// Lower bound on the σ of this view's gravity, radians: an uncertainty its fields cannot
    /// show (the classical extractor's competing readings of the lines). The solve adds to the
    /// view's gravity covariance until its largest σ reaches it; estimates and the intrinsics'
    /// covariance are unchanged. `None` or 0: no floor.
    pub gravity_sigma_floor: Option<f64>,
    /// Lower bound on the σ of log f that this view's own evidence carries (the classical
    /// extractor's competing readings give different focal lengths). A solve of this view
    /// alone raises its covariance inflation until the focal σ reaches it. With several views
    /// their agreement decides between readings, and neither the joint solve nor the streaming
    /// gate uses it: in most real chessboard views the room's verticals compete with the
    /// board's axes while the board's focal length is sound, and widening the gate for them
    /// let views whose readings disagree by 3 % into the keyframes. `None` or 0: no floor.
    pub focal_sigma_floor: Option<f64>,
}

impl FieldObservation {
    /// A view of an `image_width x image_height` image with its `fields`, and the defaults
    /// for the optional parts: timestamp 0, no gravity prior, every pixel independent
    /// (`effective_samples: None`), no intrinsics σ floor. Set them with the `with_*`
    /// methods:
    ///
    /// ```
    /// # use calib_perspective::{FieldObservation, GravityPrior, PerspectiveFields};
    /// # let fields = PerspectiveFields { width: 0, height: 0, up: vec![], latitude: vec![],
    /// #     up_confidence: vec![], latitude_confidence: vec![] };
    /// let g = GravityPrior { gravity_in_camera: nalgebra::Vector3::new(0.0, 1.0, 0.0), sigma_rad: 0.02 };
    /// let obs = FieldObservation::new(640, 480, fields).with_stamp(42).with_gravity_prior(g);
    /// assert_eq!((obs.stamp_ns, obs.effective_samples), (42, None));
    /// ```
    ///
    /// The fields are validated by `Calibrator::push` (sizes, resolution, values), not here.
    pub fn new(image_width: u32, image_height: u32, fields: PerspectiveFields) -> Self {
        Self {
            stamp_ns: 0,
            image_width,
            image_height,
            fields,
            gravity_prior: None,
            effective_samples: None,
            intrinsics_sigma_floor: None,
            gravity_sigma_floor: None,
            focal_sigma_floor: None,
        }
    }

    /// Set the timestamp of the image, nanoseconds.
    #[must_use]
    pub fn with_stamp(mut self, stamp_ns: i64) -> Self {
        self.stamp_ns = stamp_ns;
        self
    }

    /// Set a gravity prior (e.g. from an IMU).
    #[must_use]
    pub fn with_gravity_prior(mut self, prior: GravityPrior) -> Self {
        self.gravity_prior = Some(prior);
        self
    }

    /// Set the effective number of independent samples of the fields (see
    /// [`FieldObservation::effective_samples`]).
    #[must_use]
    pub fn with_effective_samples(mut self, samples: f64) -> Self {
        self.effective_samples = Some(samples);
        self
    }

    /// Set the floor of the σ of this view's gravity, radians (see
    /// [`FieldObservation::gravity_sigma_floor`]).
    #[must_use]
    pub fn with_gravity_sigma_floor(mut self, floor_rad: f64) -> Self {
        self.gravity_sigma_floor = Some(floor_rad);
        self
    }

    /// Set the floor of the σ of log f of this view's own evidence (see
    /// [`FieldObservation::focal_sigma_floor`]).
    #[must_use]
    pub fn with_focal_sigma_floor(mut self, floor: f64) -> Self {
        self.focal_sigma_floor = Some(floor);
        self
    }

    /// Set the floor of the σ of this view's intrinsics evidence `(σ of log f, σ of k)` (see
    /// [`FieldObservation::intrinsics_sigma_floor`]).
    #[must_use]
    pub fn with_intrinsics_sigma_floor(mut self, floor: [f64; 2]) -> Self {
        self.intrinsics_sigma_floor = Some(floor);
        self
    }
}

/// One field pixel prepared for the solver (compact; offsets in full-resolution pixels
/// relative to the principal point).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Px {
    pub dx: f32,
    pub dy: f32,
    pub up: [f32; 2],
    pub sin_lat: f32,
    pub c_up: f32,
    pub c_lat: f32,
}

/// A view's fields on the full field grid (structure of arrays, padded with zero-confidence
/// pixels to a multiple of the kernel tile): every view of one field resolution has the same
/// grid, so the shared-grid kernel computes the lift once for all of them.
#[derive(Debug, Clone)]
pub(crate) struct Dense {
    /// Grid identity: field width, height, scale and principal point (bits).
    pub key: (usize, usize, u64, u64, u64),
    /// Offsets from the principal point, full-resolution pixels (as `Px::dx`, `Px::dy`).
    pub dx: Vec<f32>,
    pub dy: Vec<f32>,
    /// Observed unit up, sin(latitude) and confidences (0 where masked or padding).
    pub ux: Vec<f32>,
    pub uy: Vec<f32>,
    pub sl: Vec<f32>,
    pub cu: Vec<f32>,
    pub cl: Vec<f32>,
}

impl Dense {
    fn new(key: (usize, usize, u64, u64, u64), n: usize) -> Self {
        let n = n.div_ceil(crate::solver::TILE) * crate::solver::TILE;
        let z = vec![0.0f32; n];
        Self {
            key,
            dx: z.clone(),
            dy: z.clone(),
            ux: z.clone(),
            uy: vec![-1.0; n],
            sl: z.clone(),
            cu: z.clone(),
            cl: z,
        }
    }
}

/// A validated view.
#[derive(Debug, Clone)]
pub(crate) struct View {
    pub stamp_ns: i64,
    pub px: Vec<Px>,
    pub field_width: usize,
    pub field_height: usize,
    pub rejected: usize,
    /// Unit up direction prior and its information (1/σ²).
    pub up_prior: Option<(Vector3<f64>, f64)>,
    /// Covariance inflation for correlated pixels (>= 1).
    pub inflation: f64,
    pub has_latitude: bool,
    /// Floor of the view's own intrinsics σ (log f, k) for the streaming gate.
    pub sigma_floor: Option<[f64; 2]>,
    /// Floor of the view's gravity σ, radians (0: none).
    pub gravity_floor: f64,
    /// Floor of the σ of log f of the view's own evidence (0: none).
    pub focal_floor: f64,
    /// The same pixels on the full grid, for the shared-grid kernel (`None`: use `px`).
    pub dense: Option<Dense>,
}

/// Minimum usable pixels per view.
pub(crate) const MIN_PIXELS: usize = 16;

/// Validate and prepare a view for an image of `w x h` with principal point `c`.
pub(crate) fn prepare(obs: &FieldObservation, c: [f64; 2]) -> Result<View, Error> {
    let f = &obs.fields;
    let n = f.width * f.height;
    for (what, got) in [
        ("up", f.up.len()),
        ("latitude", f.latitude.len()),
        ("up_confidence", f.up_confidence.len()),
        ("latitude_confidence", f.latitude_confidence.len()),
    ] {
        if got != n || n == 0 {
            return Err(Error::FieldBufferSize { what, got, expected: n, width: f.width, height: f.height });
        }
    }
    let sx = obs.image_width as f64 / f.width as f64;
    let sy = obs.image_height as f64 / f.height as f64;
    if !(sx > 0.0 && (sx - sy).abs() <= 1e-6 * sx) || f.width > u16::MAX as usize || f.height > u16::MAX as usize {
        return Err(Error::ResolutionMismatch {
            field_width: f.width,
            field_height: f.height,
            image_width: obs.image_width,
            image_height: obs.image_height,
            sx,
            sy,
        });
    }
    let s = sx;
    let mut px = Vec::with_capacity(n);
    let mut dense = Dense::new((f.width, f.height, s.to_bits(), c[0].to_bits(), c[1].to_bits()), n);
    let (mut non_finite, mut zero_confidence) = (0, 0);
    let mut has_latitude = false;
    for row in 0..f.height {
        for col in 0..f.width {
            let i = row * f.width + col;
            let (dx, dy) =
                ((s * col as f64 + (s - 1.0) / 2.0 - c[0]) as f32, (s * row as f64 + (s - 1.0) / 2.0 - c[1]) as f32);
            dense.dx[i] = dx;
            dense.dy[i] = dy;
            let [ux, uy] = f.up[i];
            let lat = f.latitude[i];
            let (mut cu, mut cl) = (f.up_confidence[i], f.latitude_confidence[i]);
            let norm = (ux * ux + uy * uy).sqrt();
            let up_ok = norm.is_finite() && norm > 1e-6 && cu.is_finite() && cu > 0.0;
            let lat_ok =
                lat.is_finite() && lat.abs() <= std::f32::consts::FRAC_PI_2 * 1.00001 && cl.is_finite() && cl > 0.0;
            if !(ux.is_finite() && uy.is_finite() && lat.is_finite() && cu.is_finite() && cl.is_finite()) {
                non_finite += 1;
            }
            if !up_ok {
                cu = 0.0;
            }
            if !lat_ok {
                cl = 0.0;
            }
            if cu == 0.0 && cl == 0.0 {
                if up_ok || lat_ok || (f.up_confidence[i] <= 0.0 && f.latitude_confidence[i] <= 0.0) {
                    zero_confidence += 1;
                }
                continue;
            }
            has_latitude |= cl > 0.0;
            let (nx, ny) = if up_ok { (ux / norm, uy / norm) } else { (0.0, -1.0) };
            // Field pixel (row, col) has full-resolution centre (s·col + (s−1)/2, ...).
            let p = Px { dx, dy, up: [nx, ny], sin_lat: if lat_ok { lat.sin() } else { 0.0 }, c_up: cu, c_lat: cl };
            dense.ux[i] = p.up[0];
            dense.uy[i] = p.up[1];
            dense.sl[i] = p.sin_lat;
            dense.cu[i] = p.c_up;
            dense.cl[i] = p.c_lat;
            px.push(p);
        }
    }
    if px.len() < MIN_PIXELS {
        return Err(Error::TooFewPixels { valid: px.len(), min: MIN_PIXELS, non_finite, zero_confidence });
    }
    let up_prior = match obs.gravity_prior {
        Some(g) => {
            let n = g.gravity_in_camera.norm();
            if !(n.is_finite() && n > 0.0 && g.sigma_rad.is_finite() && g.sigma_rad > 0.0) {
                return Err(Error::InvalidConfig {
                    field: "gravity_prior.sigma_rad",
                    value: g.sigma_rad,
                    why: "gravity prior needs a finite non-zero direction and sigma > 0",
                });
            }
            Some((-g.gravity_in_camera / n, 1.0 / (g.sigma_rad * g.sigma_rad)))
        }
        None => None,
    };
    let inflation = match obs.effective_samples {
        Some(e) if e.is_finite() && e > 0.0 => (px.len() as f64 / e).max(1.0),
        Some(e) => {
            return Err(Error::InvalidConfig { field: "effective_samples", value: e, why: "must be finite and > 0" });
        }
        None => 1.0,
    };
    let floor = |what: &'static str, v: Option<f64>| match v {
        Some(g) if !(g.is_finite() && g >= 0.0) => {
            Err(Error::InvalidConfig { field: what, value: g, why: "must be finite and >= 0" })
        }
        Some(g) => Ok(g),
        None => Ok(0.0),
    };
    let gravity_floor = floor("gravity_sigma_floor", obs.gravity_sigma_floor)?;
    let focal_floor = floor("focal_sigma_floor", obs.focal_sigma_floor)?;
    Ok(View {
        stamp_ns: obs.stamp_ns,
        rejected: n - px.len(),
        px,
        field_width: f.width,
        field_height: f.height,
        up_prior,
        inflation,
        has_latitude,
        sigma_floor: obs.intrinsics_sigma_floor.filter(|f| f.iter().all(|v| v.is_finite() && *v >= 0.0)),
        gravity_floor,
        focal_floor,
        dense: Some(dense),
    })
}
