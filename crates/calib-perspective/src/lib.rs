//! Perspective-field camera calibration: shared intrinsics (focal length `f` and optionally
//! one distortion parameter `k`) and per-view gravity from dense up-vector and latitude
//! fields, after GeoCalib (Veicht et al. 2024) with an exact treatment of distortion.
//!
//! # Entry points
//! - [`Calibrator`] (`new` / `push` / `progress` / `solve`): batch solve over N >= 1 views.
//! - [`stream::StreamingCalibrator`]: per-frame gravity, zoom gate, keyframes (spec §7).
//! - [`classical::extract_fields`] / [`classical::extract_fields_with`]: training-free fields
//!   from a grey image (spec §6.1, §6.2: LSD-style segments, vanishing points, Manhattan frame
//!   with focal and distortion, dense fields).
//! - [`fields_for_camera`]: exact fields of any `calib_core` camera model (ground truth).
//!
//! # Conventions
//! Camera optical frame x right, y down, z forward; pixel centres at integer coordinates;
//! principal point fixed (given, or `((W−1)/2, (H−1)/2)`). The *up* direction in the camera
//! frame is `u = (−sin r cos p, −cos r cos p, sin p)` (roll r, pitch p, positive pitch looks
//! up); physical gravity is `−u`. A field of resolution `w x h` over an image `W x H` has
//! scale `s = W/w = H/h`; field pixel (row i, col j) sits at full-resolution `(s·j + (s−1)/2,
//! s·i + (s−1)/2)`.
//!
//! # Residuals
//! With `m_d = (p − c)/f`, the model up field `û = v/|v|`, `v = J_π(X(p))·u`, and the model
//! latitude `sin φ = b(p)·u` (b the unit ray of p):
//! ```text
//! r_up  = (Û_obs − û) / σ_up            (2-vector)
//! r_lat = (sin Φ_obs − sin φ) / σ_lat
//! cost  = Σ_views Σ_pixels c_up·ρ(|r_up|²) + c_lat·ρ(r_lat²) + priors
//! ```
//! with the Huber `ρ(s) = s` for `s <= h²`, `2h√s − h²` beyond. State: per view `u ∈ S²`
//! (2-dof Householder chart), shared `ℓ = log f` and `k`. Accept/reject LM with a Schur
//! complement over the 2x2 gravity blocks.
//!
//! # Observability
//! The up field alone fixes only each view's vertical vanishing point (roll and `f·cot p`):
//! the focal length needs the latitude field, a gravity prior (IMU), a focal prior, or
//! distortion curvature. Without any of them the report says `FocalUnobservable` and
//! gives no focal length. Pitch diversity across views decouples `f` from pitch.
//!
//! # Uncertainty
//! Sandwich covariance `H⁻¹ M H⁻¹` at the solution (M = Σ per-pixel score outer products),
//! which is honest for Huber weights and unknown noise scale when pixels are independent; a
//! view's `effective_samples` inflates its contribution by `P / P_eff` for correlated
//! (e.g. classical, segment-based) fields. A view whose residuals are smaller than the stated
//! noise (`up_sigma`, `latitude_sigma`; e.g. fields rendered from a model, which fit exactly)
//! contributes its nominal information `H` instead of its (too small) score spread, so an exact
//! fit never reads as infinite certainty.
#![deny(missing_docs)]

pub mod classical;
mod error;
mod fields;
pub mod model;
mod solver;
pub(crate) mod sphere;
pub mod stream;

use calib_core::camera::{
    Camera, CameraModel, Division, Pinhole, SimpleRadial, Ucm, field_at, roll_pitch_from_up, up_from_roll_pitch,
};
use nalgebra::{DMatrix, Vector2, Vector3};

pub use calib_core::robust::RobustLoss;

pub use error::Error;
pub use fields::{FieldObservation, GravityPrior, PerspectiveFields};
pub use model::FieldModel;
pub use solver::Termination;

use fields::View;
use solver::{Settings, State};

/// Prior on the focal length (e.g. from a previous calibration).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FocalPrior {
    /// Focal length, full-resolution pixels.
    pub focal_px: f64,
    /// Standard deviation, pixels.
    pub sigma_px: f64,
}

/// Prior on the distortion parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DistortionPrior {
    /// Value.
    pub value: f64,
    /// Standard deviation.
    pub sigma: f64,
}

/// How the solver is started.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Init {
    /// Several starts (heuristic from the fields, GeoCalib's trivial start, vfov 30/60/90°),
    /// a few iterations each, then the lowest cost is refined (default).
    MultiStart,
    /// GeoCalib's trivial start: roll = pitch = 0, f = 0.7·max(W, H), k = 0 (or the priors).
    Trivial,
    /// Roll and pitch from the fields at the centre, f from the latitude span.
    Heuristic,
}

/// Configuration. Units in the field docs.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// Camera model fitted (shared by all views).
    pub model: FieldModel,
    /// Principal point, full-resolution pixels; `None`: `((W−1)/2, (H−1)/2)`.
    pub principal_point: Option<[f64; 2]>,
    /// Residual scale of the up field (unit-vector difference ≈ radians). Default 0.01.
    pub up_sigma: f64,
    /// Residual scale of sin(latitude). Default 0.01.
    pub latitude_sigma: f64,
    /// Robust loss on the scaled residual (`r/σ`). Default Huber with threshold 1
    /// (GeoCalib's 0.01 with the default sigmas).
    pub loss: RobustLoss,
    /// Optional redescending loss for a final refinement from the `loss` solution (removes
    /// the bias that asymmetric outliers leave under Huber). Default Cauchy with scale 3.
    pub refine_loss: Option<RobustLoss>,
    /// Use the up field.
    pub use_up: bool,
    /// Use the latitude field.
    pub use_latitude: bool,
    /// Optional focal prior.
    pub focal_prior: Option<FocalPrior>,
    /// Optional distortion prior.
    pub distortion_prior: Option<DistortionPrior>,
    /// Start strategy.
    pub init: Init,
    /// LM iteration limit.
    pub max_iterations: usize,
    /// Stop when the relative cost decrease is below this.
    pub cost_tolerance: f64,
    /// Stop when the step norm is below this.
    pub step_tolerance: f64,
    /// Allowed vertical field of view, degrees (the focal length is clamped to it).
    pub vfov_range_deg: (f64, f64),
    /// Normalised Schur-complement eigenvalue below which an intrinsic is unobservable.
    pub unobservable_threshold: f64,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            model: FieldModel::Pinhole,
            principal_point: None,
            up_sigma: 0.01,
            latitude_sigma: 0.01,
            loss: RobustLoss::Huber { k: 1.0 },
            refine_loss: Some(RobustLoss::Cauchy { c: 3.0 }),
            use_up: true,
            use_latitude: true,
            focal_prior: None,
            distortion_prior: None,
            init: Init::MultiStart,
            max_iterations: 30,
            cost_tolerance: 1e-10,
            step_tolerance: 1e-8,
            vfov_range_deg: (5.0, 150.0),
            unobservable_threshold: 1e-6,
        }
    }
}

/// Per-view estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewEstimate {
    /// Timestamp of the view.
    pub stamp_ns: i64,
    /// Unit up direction in the optical frame.
    pub up_in_camera: Vector3<f64>,
    /// Unit gravity direction in the optical frame (= −up).
    pub gravity_in_camera: Vector3<f64>,
    /// Roll, radians.
    pub roll_rad: f64,
    /// Pitch, radians (meaningless when the focal length is unobservable).
    pub pitch_rad: f64,
}

/// The calibration result.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    /// Model.
    pub model: FieldModel,
    /// Focal length, full-resolution pixels; `None` when unobservable.
    pub focal_px: Option<f64>,
    /// Vertical field of view `2·atan(H / 2f)`, radians; `None` when unobservable. For a
    /// distorted model this is the focal length's pinhole equivalent, not the angle the image
    /// spans (see `edge_vfov_rad`); for the UCM it inherits the strong f–ξ correlation.
    pub vfov_rad: Option<f64>,
    /// Edge-to-edge vertical field of view: the angle between the rays of the top and bottom
    /// image edges on the vertical through the principal point, radians (equal to `vfov_rad`
    /// for the pinhole); `None` when unobservable.
    pub edge_vfov_rad: Option<f64>,
    /// Distortion parameter (Brown k1, division λ or UCM ξ on normalised coordinates; 0 for
    /// the pinhole).
    pub distortion: f64,
    /// Principal point used, pixels.
    pub principal_point: [f64; 2],
    /// Image width, pixels.
    pub image_width: u32,
    /// Image height, pixels.
    pub image_height: u32,
    /// Per view, in push order.
    pub views: Vec<ViewEstimate>,
}

impl Estimate {
    /// The camera as a calib-core model (`None` when the focal length is unobservable).
    pub fn camera(&self) -> Option<Camera> {
        camera_of(self.model, self.focal_px?, self.distortion, self.principal_point).ok()
    }
}

/// Edge-to-edge vertical field of view of a model (see [`Estimate::edge_vfov_rad`]).
pub fn edge_vfov(
    model: FieldModel,
    focal_px: f64,
    distortion: f64,
    principal_point: [f64; 2],
    height: f64,
) -> Option<f64> {
    let cam = camera_of(model, focal_px, distortion, principal_point).ok()?;
    let [cx, cy] = principal_point;
    let a = cam.lift(&Vector2::new(cx, cy - height / 2.0))?;
    let b = cam.lift(&Vector2::new(cx, cy + height / 2.0))?;
    let v = (a.normalize().dot(&b.normalize())).clamp(-1.0, 1.0).acos();
    v.is_finite().then_some(v)
}

fn camera_of(model: FieldModel, f: f64, k: f64, c: [f64; 2]) -> Result<Camera, Error> {
    let pin = Pinhole::new(f, f, c[0], c[1])?;
    Ok(match model {
        FieldModel::Pinhole => pin.into(),
        FieldModel::SimpleRadial => SimpleRadial::new(pin, k)?.into(),
        FieldModel::Division => Division::new(pin, k)?.into(),
        FieldModel::Ucm => Ucm::new(pin, k)?.into(),
    })
}

/// Standard deviations of one view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewStd {
    /// Roll, radians.
    pub roll_rad: f64,
    /// Pitch, radians.
    pub pitch_rad: f64,
    /// Gravity direction (largest axis of its 2x2 tangent covariance), radians.
    pub gravity_rad: f64,
}

/// Uncertainty of the estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct Uncertainty {
    /// σ of the focal length, pixels.
    pub focal_px: f64,
    /// σ of the vertical field of view `2·atan(H / 2f)`, radians.
    pub vfov_rad: f64,
    /// σ of the edge-to-edge vertical field of view, radians.
    pub edge_vfov_rad: f64,
    /// σ of the distortion parameter (0 for the pinhole).
    pub distortion: f64,
    /// Per view.
    pub views: Vec<ViewStd>,
    /// Joint covariance in (δ1, δ2 per view in push order, log f, k): tangent-chart radians,
    /// log-focal, distortion units.
    pub covariance: DMatrix<f64>,
}

/// Residual statistics at the solution (all used pixels, inliers and outliers).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResidualStats {
    /// Median angle between observed and model up vectors, degrees.
    pub up_median_deg: f64,
    /// RMS of that angle, degrees.
    pub up_rms_deg: f64,
    /// Median absolute latitude error, degrees.
    pub latitude_median_deg: f64,
    /// RMS latitude error, degrees.
    pub latitude_rms_deg: f64,
    /// Fraction of up residuals within 3σ (`up_sigma`).
    pub up_inlier_fraction: f64,
    /// Fraction of latitude residuals within 3σ (`latitude_sigma`).
    pub latitude_inlier_fraction: f64,
}

/// What the data can and cannot determine.
#[derive(Debug, Clone, PartialEq)]
pub enum Observability {
    /// Every estimated quantity is determined.
    Observable,
    /// The focal length (and with it each view's pitch) is not determined.
    FocalUnobservable {
        /// What to do about it.
        reason: String,
    },
    /// The distortion parameter is not determined (the focal length is).
    DistortionUnobservable {
        /// What to do about it.
        reason: String,
    },
    /// A view's gravity is not determined.
    GravityUnobservable {
        /// View index.
        view: usize,
        /// Why.
        reason: String,
    },
}

/// Result of [`Calibrator::solve`].
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// The estimate.
    pub estimate: Estimate,
    /// Standard deviations and covariance; `None` when something is unobservable.
    pub uncertainty: Option<Uncertainty>,
    /// Residual statistics.
    pub residuals: ResidualStats,
    /// Field pixels used (in the model's domain, non-zero confidence).
    pub pixels_used: usize,
    /// Field pixels rejected at push (non-finite, zero confidence) or outside the domain.
    pub pixels_rejected: usize,
    /// LM iterations of the final refinement.
    pub iterations: usize,
    /// Why the LM stopped.
    pub termination: Termination,
    /// Observability verdict.
    pub observability: Observability,
    /// Cost at the chosen start and at the end.
    pub initial_cost: f64,
    /// Final cost.
    pub final_cost: f64,
    /// Which start won ("heuristic", "trivial", "vfov30", ...).
    pub init_used: &'static str,
}

impl Report {
    /// Covariance (3x3, rank 2) of view `view`'s unit gravity vector in the optical frame, from
    /// the joint covariance (`None` without uncertainty or for a bad index). The up vector has
    /// the same covariance (it is the negated gravity).
    pub fn gravity_covariance(&self, view: usize) -> Option<nalgebra::Matrix3<f64>> {
        let u = self.uncertainty.as_ref()?;
        let v = self.estimate.views.get(view)?;
        if u.covariance.nrows() < 2 * view + 2 {
            return None;
        }
        let cg = u.covariance.fixed_view::<2, 2>(2 * view, 2 * view).into_owned();
        let b = sphere::tangent_basis(&v.up_in_camera);
        Some(b * cg * b.transpose())
    }
}

/// What `push` accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Accepted {
    /// Index of the view.
    pub view: usize,
    /// Pixels kept.
    pub pixels_used: usize,
    /// Pixels masked (non-finite or zero confidence).
    pub pixels_rejected: usize,
}

/// What has been collected so far.
#[derive(Debug, Clone, PartialEq)]
pub struct Progress {
    /// Views accepted.
    pub views: usize,
    /// Pixels kept.
    pub pixels_used: usize,
    /// Whether `solve` can run.
    pub ready: bool,
    /// Whether the focal length can be expected to be observable (latitude, a gravity or
    /// focal prior present).
    pub focal_expected_observable: bool,
    /// A sentence for a person.
    pub message: String,
}

/// Batch calibrator over N >= 1 views with shared intrinsics.
#[derive(Debug, Clone)]
pub struct Calibrator {
    cfg: Config,
    views: Vec<View>,
    image: Option<(u32, u32)>,
}

pub(crate) fn validate(cfg: &Config) -> Result<(), Error> {
    let pos = |field: &'static str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(Error::InvalidConfig { field, value: v, why: "must be finite and > 0" })
        }
    };
    pos("up_sigma", cfg.up_sigma)?;
    pos("latitude_sigma", cfg.latitude_sigma)?;
    match cfg.loss {
        RobustLoss::Trivial => {}
        RobustLoss::Huber { k: t } | RobustLoss::Cauchy { c: t } | RobustLoss::Tukey { c: t } => pos("loss scale", t)?,
    }
    if let Some(RobustLoss::Huber { k: t } | RobustLoss::Cauchy { c: t } | RobustLoss::Tukey { c: t }) = cfg.refine_loss
    {
        pos("refine_loss scale", t)?;
    }
    pos("cost_tolerance", cfg.cost_tolerance)?;
    pos("step_tolerance", cfg.step_tolerance)?;
    pos("unobservable_threshold", cfg.unobservable_threshold)?;
    let (a, b) = cfg.vfov_range_deg;
    if !(a > 0.0 && a < b && b < 180.0) {
        return Err(Error::InvalidConfig { field: "vfov_range_deg", value: a, why: "need 0 < min < max < 180" });
    }
    if let Some(p) = cfg.focal_prior {
        pos("focal_prior.focal_px", p.focal_px)?;
        pos("focal_prior.sigma_px", p.sigma_px)?;
    }
    if let Some(p) = cfg.distortion_prior {
        pos("distortion_prior.sigma", p.sigma)?;
        if !p.value.is_finite() {
            return Err(Error::InvalidConfig { field: "distortion_prior.value", value: p.value, why: "not finite" });
        }
    }
    if let Some([x, y]) = cfg.principal_point
        && !(x.is_finite() && y.is_finite())
    {
        return Err(Error::InvalidConfig { field: "principal_point", value: x, why: "not finite" });
    }
    if !(cfg.use_up || cfg.use_latitude) {
        return Err(Error::InvalidConfig { field: "use_up", value: 0.0, why: "at least one of use_up / use_latitude" });
    }
    if cfg.max_iterations == 0 {
        return Err(Error::InvalidConfig { field: "max_iterations", value: 0.0, why: "must be >= 1" });
    }
    Ok(())
}

pub(crate) fn principal_point(cfg: &Config, w: u32, h: u32) -> [f64; 2] {
    cfg.principal_point.unwrap_or([(w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0])
}

pub(crate) fn settings(cfg: &Config, image_height: u32) -> Settings {
    let h = image_height as f64;
    let f_of = |vfov_deg: f64| h / 2.0 / (vfov_deg.to_radians() / 2.0).tan();
    Settings {
        model: cfg.model,
        sigma_up: cfg.up_sigma,
        sigma_lat: cfg.latitude_sigma,
        loss: cfg.loss,
        use_up: cfg.use_up,
        use_lat: cfg.use_latitude,
        intrinsics_prior: if cfg.focal_prior.is_none() && cfg.distortion_prior.is_none() {
            None
        } else {
            let (l0, il) = cfg.focal_prior.map_or((0.0, 0.0), |p| (p.focal_px.ln(), (p.focal_px / p.sigma_px).powi(2)));
            let (k0, ik) = cfg.distortion_prior.map_or((0.0, 0.0), |p| (p.value, 1.0 / (p.sigma * p.sigma)));
            Some(([l0, k0], [[il, 0.0], [0.0, ik]]))
        },
        l_range: (f_of(cfg.vfov_range_deg.1).ln(), f_of(cfg.vfov_range_deg.0).ln()),
        k_range: cfg.model.distortion_range(),
        cost_tolerance: cfg.cost_tolerance,
        step_tolerance: cfg.step_tolerance,
        lambda0: 0.1,
    }
}

impl Calibrator {
    /// New calibrator; a bad config is an error.
    pub fn new(cfg: Config) -> Result<Self, Error> {
        validate(&cfg)?;
        Ok(Self { cfg, views: Vec::new(), image: None })
    }

    /// Add one view. An unusable view is returned as `Err` (the calibrator is unchanged).
    pub fn push(&mut self, obs: &FieldObservation) -> Result<Accepted, Error> {
        if let Some((w, h)) = self.image
            && (w, h) != (obs.image_width, obs.image_height)
        {
            return Err(Error::ImageSizeChanged {
                width: w,
                height: h,
                got_width: obs.image_width,
                got_height: obs.image_height,
            });
        }
        let c = principal_point(&self.cfg, obs.image_width, obs.image_height);
        let v = fields::prepare(obs, c)?;
        let acc = Accepted { view: self.views.len(), pixels_used: v.px.len(), pixels_rejected: v.rejected };
        self.image = Some((obs.image_width, obs.image_height));
        self.views.push(v);
        Ok(acc)
    }

    /// Progress so far.
    pub fn progress(&self) -> Progress {
        let has_lat = self.cfg.use_latitude && self.views.iter().any(|v| v.has_latitude);
        let has_grav = self.views.iter().any(|v| v.up_prior.is_some());
        let focal_ok = has_lat || has_grav || self.cfg.focal_prior.is_some();
        let message = if self.views.is_empty() {
            "no views yet".to_string()
        } else if !focal_ok {
            "up fields only: the focal length is not observable; add latitude fields, an IMU gravity prior or a focal prior".to_string()
        } else {
            format!("{} views ready to solve", self.views.len())
        };
        Progress {
            views: self.views.len(),
            pixels_used: self.views.iter().map(|v| v.px.len()).sum(),
            ready: !self.views.is_empty(),
            focal_expected_observable: focal_ok,
            message,
        }
    }

    /// The trivial start of the solver, prepared once for [`Calibrator::lm_iteration_from`]
    /// (benchmarks time iterations without the start-up heuristics).
    pub fn lm_start(&self) -> Result<LmStart, Error> {
        let (w, h) = self.image.ok_or(Error::NoViews)?;
        let st = settings(&self.cfg, h);
        let cfg = Config { init: Init::Trivial, ..self.cfg.clone() };
        let (_, s0) = init_candidates(&cfg, &st, &self.views, w, h).into_iter().next().ok_or(Error::NoViews)?;
        Ok(LmStart { settings: st, state: s0 })
    }

    /// One LM iteration from `start` (linearisation of every view, damped Schur step, cost of
    /// the candidate); returns the candidate's cost. For benchmarks.
    pub fn lm_iteration_from(&self, start: &LmStart) -> Result<f64, Error> {
        let (st, s0) = (&start.settings, &start.state);
        let (_, lins) = st.build(&self.views, s0, false);
        let (dg, dc) = st.step(&lins, s0, st.lambda0, false).ok_or(Error::NoViews)?;
        Ok(st.cost(&self.views, &st.apply(s0, &dg, dc)))
    }

    /// `n` iterations of the solver's own LM loop from `start` (each: damped Schur step and
    /// one linearisation of the candidate, whose cost comes with it), tolerances off; returns
    /// the final cost and the iterations run. For benchmarks.
    pub fn lm_iterations_from(&self, start: &LmStart, n: usize) -> (f64, usize) {
        let st = Settings { cost_tolerance: 0.0, step_tolerance: 0.0, ..start.settings.clone() };
        let (_, cost, it, _) = st.lm(&self.views, start.state.clone(), n, false);
        (cost, it)
    }

    /// [`Calibrator::lm_start`] then one [`Calibrator::lm_iteration_from`].
    pub fn lm_iteration(&self) -> Result<f64, Error> {
        self.lm_iteration_from(&self.lm_start()?)
    }

    /// Drop the full-grid copies of the views so that every pass runs the per-view kernels
    /// (benchmarks compare them with the shared-grid kernel; results agree to rounding).
    #[doc(hidden)]
    pub fn use_per_view_kernels(&mut self) {
        for v in &mut self.views {
            v.dense = None;
        }
    }

    /// Solve from a given start (focal length in pixels, distortion, unit up direction per
    /// view): studies use it to start at the ground truth and tell a wrong basin of the
    /// normal solve from the information limit of the fields.
    pub fn solve_from(&self, focal_px: f64, distortion: f64, ups: &[Vector3<f64>]) -> Result<Report, Error> {
        let (w, h) = self.image.ok_or(Error::NoViews)?;
        if ups.len() != self.views.len() || !(focal_px.is_finite() && focal_px > 0.0) {
            return Err(Error::InvalidConfig {
                field: "solve_from",
                value: ups.len() as f64,
                why: "need one up direction per view and a finite positive focal length",
            });
        }
        let s0 = solver::State { ups: ups.iter().map(|u| u.normalize()).collect(), l: focal_px.ln(), k: distortion };
        solve_views(&self.cfg, &self.views, w, h, Some(s0), None, self.cfg.max_iterations)
    }

    /// Solve. `Err` only without views.
    pub fn solve(&self) -> Result<Report, Error> {
        let (w, h) = self.image.ok_or(Error::NoViews)?;
        solve_views(&self.cfg, &self.views, w, h, None, None, self.cfg.max_iterations)
    }
}

/// A prepared solver start (see [`Calibrator::lm_start`]).
#[derive(Debug, Clone)]
pub struct LmStart {
    settings: solver::Settings,
    state: solver::State,
}

/// Gaussian prior on (ℓ = log f, k): mean and information.
pub(crate) type IntrinsicsPrior = ([f64; 2], [[f64; 2]; 2]);

/// Product of two Gaussian priors on (ℓ, k) (informations add; the mean is the
/// information-weighted mean, computed per block so a zero-information k is fine).
pub(crate) fn merge_priors(a: Option<IntrinsicsPrior>, b: Option<IntrinsicsPrior>) -> Option<IntrinsicsPrior> {
    match (a, b) {
        (None, x) | (x, None) => x,
        (Some((ma, ia)), Some((mb, ib))) => {
            let info = nalgebra::Matrix2::new(
                ia[0][0] + ib[0][0],
                ia[0][1] + ib[0][1],
                ia[1][0] + ib[1][0],
                ia[1][1] + ib[1][1],
            );
            let rhs = nalgebra::Matrix2::new(ia[0][0], ia[0][1], ia[1][0], ia[1][1]) * Vector2::new(ma[0], ma[1])
                + nalgebra::Matrix2::new(ib[0][0], ib[0][1], ib[1][0], ib[1][1]) * Vector2::new(mb[0], mb[1]);
            let mean = if info[(1, 1)] > 0.0 {
                info.try_inverse().map_or(Vector2::new(ma[0], ma[1]), |i| i * rhs)
            } else {
                Vector2::new(rhs[0] / info[(0, 0)].max(1e-300), 0.0)
            };
            Some(([mean[0], mean[1]], [[info[(0, 0)], info[(0, 1)]], [info[(1, 0)], info[(1, 1)]]]))
        }
    }
}

/// Starting points (name, state).
fn init_candidates(cfg: &Config, st: &Settings, views: &[View], w: u32, h: u32) -> Vec<(&'static str, State)> {
    let k0 = cfg.distortion_prior.map_or(0.0, |p| p.value).clamp(st.k_range.0, st.k_range.1);
    let f_trivial = cfg.focal_prior.map_or(0.7 * w.max(h) as f64, |p| p.focal_px);
    let clamp_l = |f: f64| f.ln().clamp(st.l_range.0, st.l_range.1);
    let quarter = std::f64::consts::FRAC_PI_4;
    let mut f_heur = Vec::new();
    let heur_ups: Vec<Vector3<f64>> = views
        .iter()
        .map(|v| {
            if let Some((u, _)) = v.up_prior {
                return u;
            }
            let centre =
                v.px.iter()
                    .filter(|p| p.c_up > 0.0)
                    .min_by(|a, b| (a.dx * a.dx + a.dy * a.dy).total_cmp(&(b.dx * b.dx + b.dy * b.dy)));
            let roll = centre.map_or(0.0, |p| (-p.up[0] as f64).atan2(-p.up[1] as f64)).clamp(-quarter, quarter);
            let lat = |sel: &dyn Fn(&fields::Px) -> f32| {
                v.px.iter().filter(|p| p.c_lat > 0.0).min_by(|a, b| sel(a).total_cmp(&sel(b)))
            };
            let pc = lat(&|p| p.dx * p.dx + p.dy * p.dy);
            let pitch = pc.map_or(0.0, |p| (p.sin_lat as f64).asin()).clamp(-quarter, quarter);
            // Latitude span along the vertical through the centre: exact vfov for roll 0.
            let top = lat(&|p| p.dx.abs() * 4.0 + p.dy);
            let bottom = lat(&|p| p.dx.abs() * 4.0 - p.dy);
            if let (Some(t), Some(b)) = (top, bottom) {
                let dphi = ((t.sin_lat as f64).asin() - (b.sin_lat as f64).asin()).abs();
                let half = ((b.dy - t.dy) as f64 / 2.0).abs();
                let dphi = dphi.clamp(20f64.to_radians() * half / (h as f64 / 2.0), 120f64.to_radians());
                if half > 0.0 && dphi > 0.0 {
                    f_heur.push(half / (dphi / 2.0).tan());
                }
            }
            up_from_roll_pitch(roll, pitch)
        })
        .collect();
    f_heur.sort_by(f64::total_cmp);
    let f_h =
        cfg.focal_prior.map(|p| p.focal_px).or_else(|| f_heur.get(f_heur.len() / 2).copied()).unwrap_or(f_trivial);
    let level: Vec<Vector3<f64>> =
        views.iter().map(|v| v.up_prior.map_or(up_from_roll_pitch(0.0, 0.0), |p| p.0)).collect();
    let mk = |ups: &Vec<Vector3<f64>>, f: f64| State { ups: ups.clone(), l: clamp_l(f), k: k0 };
    match cfg.init {
        Init::Trivial => vec![("trivial", mk(&level, f_trivial))],
        Init::Heuristic => vec![("heuristic", mk(&heur_ups, f_h))],
        Init::MultiStart => {
            let fv = |deg: f64| h as f64 / 2.0 / (deg.to_radians() / 2.0).tan();
            let mut c = vec![("heuristic", mk(&heur_ups, f_h)), ("trivial", mk(&level, f_trivial))];
            if cfg.focal_prior.is_none() {
                c.push(("vfov30", mk(&heur_ups, fv(30.0))));
                c.push(("vfov60", mk(&heur_ups, fv(60.0))));
                c.push(("vfov90", mk(&heur_ups, fv(90.0))));
            }
            c
        }
    }
}

/// Iterations spent on each start of a multi-start before picking the best.
const MULTI_START_ITERATIONS: usize = 4;
/// Pixels per view (about) used to compare the starts of a multi-start.
const MULTI_START_PIXELS: usize = 1200;

/// Solve over prepared views, optionally from a given start.
pub(crate) fn solve_views(
    cfg: &Config,
    views: &[View],
    w: u32,
    h: u32,
    start: Option<State>,
    extra_prior: Option<IntrinsicsPrior>,
    max_iterations: usize,
) -> Result<Report, Error> {
    if views.is_empty() {
        return Err(Error::NoViews);
    }
    let mut st = settings(cfg, h);
    st.intrinsics_prior = merge_priors(st.intrinsics_prior, extra_prior);
    let (name, s0) = match start {
        Some(s) => ("given", s),
        None => {
            let cands = init_candidates(cfg, &st, views, w, h);
            if cands.len() == 1 {
                cands.into_iter().next().ok_or(Error::NoViews)?
            } else {
                // Starts are compared on a strided subsample of each view (cheap, and the
                // ranking of basins does not need every pixel).
                let sub: Vec<View> = views
                    .iter()
                    .map(|v| {
                        let stride = (v.px.len() / MULTI_START_PIXELS).max(1);
                        View { px: v.px.iter().step_by(stride).copied().collect(), dense: None, ..v.clone() }
                    })
                    .collect();
                let mut best: Option<(&'static str, State, f64)> = None;
                for (n, s) in cands {
                    let (s, c, _, _) = st.lm(&sub, s, MULTI_START_ITERATIONS, false);
                    if best.as_ref().is_none_or(|b| c < b.2) {
                        best = Some((n, s, c));
                    }
                }
                best.map(|(n, s, _)| (n, s)).ok_or(Error::NoViews)?
            }
        }
    };
    let initial_cost = st.cost(views, &s0);
    let (mut s, mut final_cost, mut iterations, mut termination) = st.lm(views, s0, max_iterations, false);
    if let Some(loss) = cfg.refine_loss {
        st.loss = loss;
        let (s2, c2, it2, t2) = st.lm(views, s, max_iterations, false);
        (s, final_cost, termination) = (s2, c2, t2);
        iterations += it2;
    }
    Ok(finish(cfg, &st, views, w, h, s, initial_cost, final_cost, iterations, termination, name))
}

#[allow(clippy::too_many_arguments)]
fn finish(
    cfg: &Config,
    st: &Settings,
    views: &[View],
    w: u32,
    h: u32,
    s: State,
    initial_cost: f64,
    final_cost: f64,
    iterations: usize,
    termination: Termination,
    init_used: &'static str,
) -> Report {
    let p = st.p();
    let n = views.len();
    let (hm, bm, mut mm, lins) = st.joint_matrices(views, &s);
    let observability = observability(cfg, &hm, n, p);
    let f = s.l.exp();
    let focal_ok = !matches!(observability, Observability::FocalUnobservable { .. });
    let c = principal_point(cfg, w, h);
    let hh = h as f64;
    let vfov = 2.0 * (hh / (2.0 * f)).atan();
    let uncertainty = if matches!(observability, Observability::Observable) {
        bm.clone().lu().try_inverse().map(|hi| {
            let mut cov = &hi * &mm * &hi;
            // σ floors (competing readings of a view's lines, see `FieldObservation`).
            // Focal, one view: its inflation rises until its σ of log f reaches the floor (the
            // variance scales with it exactly). With several views it is not applied: their
            // agreement is what decides between readings, and inflating a view's whole evidence
            // for its focal reading would also discard its gravity and distortion evidence
            // (real chessboard views: the board's focal length is sound while the room's
            // verticals compete with the board's).
            if let ([v], [l]) = (views, lins.as_slice()) {
                let floor2 = v.focal_floor * v.focal_floor;
                if let Some(var) = st.view_log_f_variance(l, v)
                    && floor2 > var
                {
                    mm = st.assemble(views, &lins, &s, Some(&[floor2 / var])).2;
                    cov = &hi * &mm * &hi;
                }
            }
            // Gravity: the reading's own uncertainty adds to the view's gravity block (the
            // estimate is that of the chosen reading; the alternative is as likely as the
            // mixture says), raising its largest σ to the floor.
            for (i, v) in views.iter().enumerate() {
                let cg = cov.fixed_view::<2, 2>(2 * i, 2 * i).into_owned();
                let var = nalgebra::SymmetricEigen::new(cg).eigenvalues.max();
                let add = v.gravity_floor * v.gravity_floor - var;
                if add > 0.0 {
                    cov[(2 * i, 2 * i)] += add;
                    cov[(2 * i + 1, 2 * i + 1)] += add;
                }
            }
            let dvfov_df = -4.0 * hh / (4.0 * f * f + hh * hh);
            let sl = cov[(2 * n, 2 * n)].max(0.0).sqrt();
            let views_std = s
                .ups
                .iter()
                .enumerate()
                .map(|(i, u)| {
                    let cg = cov.fixed_view::<2, 2>(2 * i, 2 * i).into_owned();
                    let b = sphere::tangent_basis(u);
                    let cp = u.z.clamp(-1.0, 1.0).asin().cos().max(1e-12);
                    let jp = b.row(2) / cp;
                    let jr = (Vector3::new(u.y, -u.x, 0.0).transpose() * b) / (cp * cp);
                    let eig = nalgebra::SymmetricEigen::new(cg);
                    ViewStd {
                        roll_rad: (jr * cg * jr.transpose())[(0, 0)].max(0.0).sqrt(),
                        pitch_rad: (jp * cg * jp.transpose())[(0, 0)].max(0.0).sqrt(),
                        gravity_rad: eig.eigenvalues.max().max(0.0).sqrt(),
                    }
                })
                .collect();
            // σ of the edge vfov from the (ℓ, k) block and one-sided differences.
            let edge_sigma = {
                let e0 = edge_vfov(cfg.model, f, s.k, c, hh);
                let dl = edge_vfov(cfg.model, (s.l + 1e-6).exp(), s.k, c, hh);
                let dk = if p == 2 { edge_vfov(cfg.model, f, s.k + 1e-6, c, hh) } else { e0 };
                match (e0, dl, dk) {
                    (Some(e0), Some(dl), Some(dk)) => {
                        let j = [(dl - e0) / 1e-6, (dk - e0) / 1e-6];
                        let mut var = 0.0;
                        for a in 0..p {
                            for b in 0..p {
                                var += j[a] * cov[(2 * n + a, 2 * n + b)] * j[b];
                            }
                        }
                        var.max(0.0).sqrt()
                    }
                    _ => f64::NAN,
                }
            };
            Uncertainty {
                focal_px: f * sl,
                vfov_rad: dvfov_df.abs() * f * sl,
                edge_vfov_rad: edge_sigma,
                distortion: if p == 2 { cov[(2 * n + 1, 2 * n + 1)].max(0.0).sqrt() } else { 0.0 },
                views: views_std,
                covariance: cov,
            }
        })
    } else {
        None
    };
    let residuals = residual_stats(st, views, &s);
    let used: usize = lins.iter().map(|l| l.used).sum();
    let total: usize = views.iter().map(|v| v.field_width * v.field_height).sum();
    Report {
        estimate: Estimate {
            model: cfg.model,
            focal_px: focal_ok.then_some(f),
            vfov_rad: focal_ok.then_some(vfov),
            edge_vfov_rad: if focal_ok { edge_vfov(cfg.model, f, s.k, c, hh) } else { None },
            distortion: if p == 2 { s.k } else { 0.0 },
            principal_point: c,
            image_width: w,
            image_height: h,
            views: views
                .iter()
                .zip(&s.ups)
                .map(|(v, u)| {
                    let (roll, pitch) = roll_pitch_from_up(u);
                    ViewEstimate {
                        stamp_ns: v.stamp_ns,
                        up_in_camera: *u,
                        gravity_in_camera: -u,
                        roll_rad: roll,
                        pitch_rad: pitch,
                    }
                })
                .collect(),
        },
        uncertainty,
        residuals,
        pixels_used: used,
        pixels_rejected: total - used,
        iterations,
        termination,
        observability,
        initial_cost,
        final_cost,
        init_used,
    }
}

fn observability(cfg: &Config, hm: &DMatrix<f64>, n: usize, p: usize) -> Observability {
    let thr = cfg.unobservable_threshold;
    let mut s = hm.view((2 * n, 2 * n), (p, p)).into_owned();
    for i in 0..n {
        let hgg = hm.fixed_view::<2, 2>(2 * i, 2 * i).into_owned();
        let e = nalgebra::SymmetricEigen::new(hgg);
        let (lo, hi) = (e.eigenvalues.min(), e.eigenvalues.max());
        let Some(gi) = hgg.try_inverse().filter(|_| hi > 0.0 && lo > thr * thr * hi) else {
            return Observability::GravityUnobservable {
                view: i,
                reason: format!(
                    "view {i}: its fields do not constrain both gravity angles (information eigenvalues {lo:.3e}, {hi:.3e})"
                ),
            };
        };
        let hgc = hm.view((2 * i, 2 * n), (2, p)).into_owned();
        s -= hgc.transpose() * gi * hgc;
    }
    let d: Vec<f64> = (0..p).map(|a| hm[(2 * n + a, 2 * n + a)].max(1e-300).sqrt()).collect();
    let sn = DMatrix::from_fn(p, p, |a, b| s[(a, b)] / (d[a] * d[b]));
    let e = nalgebra::SymmetricEigen::new(sn);
    let (imin, &lmin) = e.eigenvalues.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1)).unwrap_or((0, &0.0));
    if lmin < thr {
        let focal_part = e.eigenvectors[(0, imin)].abs();
        if focal_part > 0.5 {
            return Observability::FocalUnobservable {
                reason: format!(
                    "the focal length is not determined (normalised marginal information {lmin:.2e} < {thr:.0e}): up fields alone fix only each view's vertical vanishing point; add latitude fields, an IMU gravity prior or a focal prior"
                ),
            };
        }
        return Observability::DistortionUnobservable {
            reason: format!(
                "the distortion parameter is not determined (normalised marginal information {lmin:.2e}); add views with more pitch variety or a distortion prior"
            ),
        };
    }
    Observability::Observable
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let m = v.len() / 2;
    *v.select_nth_unstable_by(m, f64::total_cmp).1
}

/// Residuals within this many sigmas count as inliers in [`ResidualStats`].
const INLIER_SIGMAS: f64 = 3.0;

fn residual_stats(st: &Settings, views: &[View], s: &State) -> ResidualStats {
    let (mut ue, mut le) = (Vec::new(), Vec::new());
    let (mut uin, mut lin) = (0usize, 0usize);
    let inv_f = (-s.l).exp();
    for (v, u) in views.iter().zip(&s.ups) {
        let fr = model::UpFrame::new(*u, &sphere::tangent_basis(u));
        for p in &v.px {
            let Some(e) = model::eval_pixel(st.model, p.dx as f64 * inv_f, p.dy as f64 * inv_f, s.k, &fr, false) else {
                continue;
            };
            if p.c_up > 0.0 {
                let (ox, oy) = (p.up[0] as f64, p.up[1] as f64);
                let ang = (ox * e.up[1] - oy * e.up[0]).atan2(ox * e.up[0] + oy * e.up[1]).abs();
                ue.push(ang.to_degrees());
                let r2 = (ox - e.up[0]).powi(2) + (oy - e.up[1]).powi(2);
                uin += usize::from(r2 <= (INLIER_SIGMAS * st.sigma_up).powi(2));
            }
            if p.c_lat > 0.0 {
                let d = ((p.sin_lat as f64).asin() - e.sin_lat.clamp(-1.0, 1.0).asin()).abs();
                le.push(d.to_degrees());
                let r = p.sin_lat as f64 - e.sin_lat;
                lin += usize::from(r * r <= (INLIER_SIGMAS * st.sigma_lat).powi(2));
            }
        }
    }
    let rms = |v: &[f64]| {
        if v.is_empty() { f64::NAN } else { (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt() }
    };
    let frac = |a: usize, v: &[f64]| if v.is_empty() { f64::NAN } else { a as f64 / v.len() as f64 };
    ResidualStats {
        up_rms_deg: rms(&ue),
        latitude_rms_deg: rms(&le),
        up_inlier_fraction: frac(uin, &ue),
        latitude_inlier_fraction: frac(lin, &le),
        up_median_deg: median(&mut ue),
        latitude_median_deg: median(&mut le),
    }
}

/// Exact perspective fields of any calib-core camera for the up direction `up_in_camera`
/// at a field resolution `field_width x field_height` of an image `image_width x
/// image_height` (confidence 1; pixels outside the model's domain get confidence 0).
pub fn fields_for_camera<C: CameraModel + ?Sized>(
    camera: &C,
    up_in_camera: &Vector3<f64>,
    image_width: u32,
    _image_height: u32,
    field_width: usize,
    field_height: usize,
) -> PerspectiveFields {
    let n = field_width * field_height;
    let s = image_width as f64 / field_width.max(1) as f64;
    let mut out = PerspectiveFields {
        width: field_width,
        height: field_height,
        up: vec![[0.0, -1.0]; n],
        latitude: vec![0.0; n],
        up_confidence: vec![0.0; n],
        latitude_confidence: vec![0.0; n],
    };
    for row in 0..field_height {
        for col in 0..field_width {
            let px = Vector2::new(s * col as f64 + (s - 1.0) / 2.0, s * row as f64 + (s - 1.0) / 2.0);
            if let Some(f) = field_at(camera, &px, up_in_camera) {
                let i = row * field_width + col;
                out.up[i] = [f.up.x as f32, f.up.y as f32];
                out.latitude[i] = f.latitude as f32;
                out.up_confidence[i] = 1.0;
                out.latitude_confidence[i] = 1.0;
            }
        }
    }
    out
}
