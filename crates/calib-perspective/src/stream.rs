//! Streaming / online calibration for a robot (spec §7): per-frame gravity with fixed
//! intrinsics, a χ² gate on each frame's own intrinsics evidence (detects zoom or refocus
//! and resets after repeated rejections), keyframe selection by information gain and
//! (roll, pitch) coverage, marginalisation of dropped keyframes into a Gaussian prior on the
//! intrinsics, periodic joint LM over the window, and a convergence test.
use std::collections::BTreeSet;

use calib_core::camera::{roll_pitch_from_up, up_from_roll_pitch};
use nalgebra::{DMatrix, DVector, Vector3};

use crate::fields::{self, View};
use crate::solver::{Settings, State};
use crate::{
    Config, Error, IntrinsicsPrior, Observability, Report, merge_priors, principal_point, settings, solve_views,
    validate,
};

/// Configuration of the streaming calibrator.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamConfig {
    /// Solver configuration (model, loss, priors, ...).
    pub base: Config,
    /// Keyframe window size (spec: 20–50).
    pub max_keyframes: usize,
    /// Accept a keyframe when `log det(Λ + S_n) − log det(Λ)` exceeds this (nats).
    pub info_gain_threshold: f64,
    /// (roll, pitch) coverage bin size, degrees.
    pub bin_deg: f64,
    /// Run a joint LM every this many new keyframes.
    pub joint_every: usize,
    /// Iterations of that joint LM.
    pub joint_iterations: usize,
    /// Gauss–Newton iterations of the per-frame gravity fit.
    pub per_frame_iterations: usize,
    /// Consecutive gate rejections that trigger a reset (zoom / refocus).
    pub reset_after_rejections: usize,
    /// Convergence: σ_f / f below this.
    pub converged_rel_focal: f64,
    /// Convergence: σ_vfov below this, degrees.
    pub converged_vfov_deg: f64,
    /// Convergence: σ_k below this (distortion models).
    pub converged_distortion: f64,
    /// Convergence: at least this many keyframes...
    pub min_keyframes: usize,
    /// ... spanning at least this much pitch, degrees.
    pub min_pitch_span_deg: f64,
    /// Convergence: the intrinsics moved less than this many σ over the last
    /// `drift_window` keyframes.
    pub drift_sigmas: f64,
    /// See `drift_sigmas`.
    pub drift_window: usize,
}

impl Default for StreamConfig {
    fn default() -> Self {
        Self {
            base: Config::default(),
            max_keyframes: 30,
            info_gain_threshold: 0.01,
            bin_deg: 10.0,
            joint_every: 5,
            joint_iterations: 7,
            per_frame_iterations: 3,
            reset_after_rejections: 3,
            converged_rel_focal: 0.005,
            converged_vfov_deg: 0.2,
            converged_distortion: 0.01,
            min_keyframes: 5,
            min_pitch_span_deg: 20.0,
            drift_sigmas: 0.5,
            drift_window: 10,
        }
    }
}

/// What happened to a frame.
#[derive(Debug, Clone, PartialEq)]
pub enum FrameDecision {
    /// First usable frame: the intrinsics were initialised from it alone.
    Bootstrap,
    /// The frame alone does not determine the intrinsics yet (no estimate to track with).
    NotObservable {
        /// Why.
        reason: String,
    },
    /// Became a keyframe.
    Keyframe {
        /// Information gain on the intrinsics, nats.
        info_gain: f64,
        /// Whether it filled an empty (roll, pitch) bin.
        new_bin: bool,
    },
    /// Gravity estimated with the current intrinsics; not informative enough to keep.
    Tracked {
        /// Information gain, nats.
        info_gain: f64,
    },
    /// The frame's intrinsics evidence disagrees with the current estimate.
    GateRejected {
        /// Mahalanobis distance² of the disagreement.
        d2: f64,
        /// χ²_p(0.99) threshold.
        threshold: f64,
    },
    /// Too many consecutive rejections: the window was cleared and the intrinsics
    /// re-initialised from this frame (zoom or refocus).
    Reset {
        /// d² of this frame against the old estimate.
        d2: f64,
    },
}

/// Result of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameResult {
    /// Timestamp.
    pub stamp_ns: i64,
    /// Gravity direction in the camera frame (unit, pointing down); `None` before bootstrap.
    pub gravity_in_camera: Option<Vector3<f64>>,
    /// Roll, radians.
    pub roll_rad: f64,
    /// Pitch, radians.
    pub pitch_rad: f64,
    /// What was done with the frame.
    pub decision: FrameDecision,
}

/// State of the stream for a person or a progress topic.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamProgress {
    /// Frames pushed.
    pub frames: usize,
    /// Keyframes in the window.
    pub keyframes: usize,
    /// Keyframes marginalised into the prior.
    pub marginalised: usize,
    /// Resets so far.
    pub resets: usize,
    /// Current focal length, pixels.
    pub focal_px: Option<f64>,
    /// Its σ, pixels.
    pub sigma_focal_px: Option<f64>,
    /// σ of the vertical field of view, degrees.
    pub sigma_vfov_deg: Option<f64>,
    /// Current distortion parameter.
    pub distortion: Option<f64>,
    /// Pitch span of the keyframes, degrees.
    pub pitch_span_deg: f64,
    /// All convergence criteria met.
    pub converged: bool,
    /// What is missing, for a person.
    pub message: String,
}

#[derive(Debug, Clone)]
struct Keyframe {
    view: View,
    up: Vector3<f64>,
    /// Information of this frame on the intrinsics (p x p) at insertion.
    info: DMatrix<f64>,
}

/// The streaming calibrator. Push frames in time order.
#[derive(Debug, Clone)]
pub struct StreamingCalibrator {
    cfg: StreamConfig,
    image: Option<(u32, u32)>,
    keyframes: Vec<Keyframe>,
    /// (ℓ, k) and its covariance (p x p).
    intr: Option<([f64; 2], DMatrix<f64>)>,
    prior: Option<IntrinsicsPrior>,
    bins: BTreeSet<(i64, i64)>,
    since_joint: usize,
    rejections: usize,
    /// The current run of gate-refused frames (the new window if they trigger a reset).
    refused: Vec<View>,
    history: Vec<[f64; 2]>,
    last_up: Option<Vector3<f64>>,
    frames: usize,
    resets: usize,
    marginalised: usize,
}

/// A frame whose information gain on the intrinsics is below this (nats) carries no
/// intrinsics evidence.
const NEGLIGIBLE_INFO_GAIN: f64 = 1e-4;

/// LM iterations of a frame's own intrinsics fit for the gate.
const FRAME_ALONE_ITERATIONS: usize = 15;

/// χ²_p(0.99) for p = 1, 2.
const CHI2_99: [f64; 2] = [6.635, 9.210];

fn logdet(m: &DMatrix<f64>) -> f64 {
    m.clone().cholesky().map_or(f64::NEG_INFINITY, |c| 2.0 * c.l().diagonal().iter().map(|d| d.ln()).sum::<f64>())
}

/// `sigma` raised to at least `diag(floor²)` in the matrix sense (the smallest covariance
/// `>= sigma` and `>= diag(floor²)` along the whitened eigen-directions): a per-diagonal max
/// would leave a thin direction of strongly correlated (log f, k) evidence (the dense fields a
/// classical extractor renders from its own estimate) as overconfident as before.
fn floor_covariance(sigma: &DMatrix<f64>, floor: &[f64; 2]) -> DMatrix<f64> {
    let p = sigma.nrows();
    let d: Vec<f64> = (0..p).map(|i| floor.get(i).copied().unwrap_or(0.0).max(1e-12)).collect();
    let w = DMatrix::from_fn(p, p, |i, j| 0.5 * (sigma[(i, j)] + sigma[(j, i)]) / (d[i] * d[j]));
    let e = nalgebra::SymmetricEigen::new(w);
    let vals = e.eigenvalues.map(|v| if v.is_finite() { v.max(1.0) } else { v });
    let w2 = &e.eigenvectors * DMatrix::from_diagonal(&vals) * e.eigenvectors.transpose();
    DMatrix::from_fn(p, p, |i, j| w2[(i, j)] * d[i] * d[j])
}

impl StreamingCalibrator {
    /// New streaming calibrator; a bad config is an error.
    pub fn new(cfg: StreamConfig) -> Result<Self, Error> {
        validate(&cfg.base)?;
        if cfg.max_keyframes < 2
            || cfg.joint_every == 0
            || cfg.per_frame_iterations == 0
            || cfg.reset_after_rejections == 0
        {
            return Err(Error::InvalidConfig {
                field: "max_keyframes/joint_every/per_frame_iterations/reset_after_rejections",
                value: cfg.max_keyframes as f64,
                why: "max_keyframes >= 2, the others >= 1",
            });
        }
        if !(cfg.bin_deg > 0.0 && cfg.info_gain_threshold >= 0.0) {
            return Err(Error::InvalidConfig {
                field: "bin_deg",
                value: cfg.bin_deg,
                why: "bin_deg > 0 and info_gain_threshold >= 0",
            });
        }
        Ok(Self {
            cfg,
            image: None,
            keyframes: Vec::new(),
            intr: None,
            prior: None,
            bins: BTreeSet::new(),
            since_joint: 0,
            rejections: 0,
            refused: Vec::new(),
            history: Vec::new(),
            last_up: None,
            frames: 0,
            resets: 0,
            marginalised: 0,
        })
    }

    fn st(&self) -> Settings {
        settings(&self.cfg.base, self.image.map_or(1, |i| i.1))
    }

    fn p(&self) -> usize {
        self.cfg.base.model.num_intrinsics()
    }

    fn bin_of(&self, up: &Vector3<f64>) -> (i64, i64) {
        let (r, p) = roll_pitch_from_up(up);
        let b = self.cfg.bin_deg.to_radians();
        ((r / b).floor() as i64, (p / b).floor() as i64)
    }

    /// Covariance (p x p) of the intrinsics from a report.
    fn intr_cov(&self, r: &Report) -> Option<DMatrix<f64>> {
        let u = r.uncertainty.as_ref()?;
        let n = r.estimate.views.len();
        let p = self.p();
        Some(u.covariance.view((2 * n, 2 * n), (p, p)).into_owned())
    }

    fn reset(&mut self) {
        self.keyframes.clear();
        self.intr = None;
        self.prior = None;
        self.bins.clear();
        self.since_joint = 0;
        self.rejections = 0;
        self.refused.clear();
        self.history.clear();
    }

    fn bootstrap(&mut self, view: View) -> Result<FrameDecision, Error> {
        self.bootstrap_many(vec![view])
    }

    /// Initialise the intrinsics from `views` jointly (one frame at start-up; after a reset,
    /// the run of mutually consistent frames the gate refused).
    fn bootstrap_many(&mut self, views: Vec<View>) -> Result<FrameDecision, Error> {
        let (w, h) = self.image.ok_or(Error::NoViews)?;
        let r = solve_views(&self.cfg.base, &views, w, h, None, None, self.cfg.base.max_iterations)?;
        let cov = match (&r.observability, self.intr_cov(&r)) {
            (Observability::Observable, Some(c)) => c,
            (o, _) => return Ok(FrameDecision::NotObservable { reason: format!("{o:?}") }),
        };
        let l = r.estimate.focal_px.unwrap_or(1.0).ln();
        let n = views.len() as f64;
        let mut cov = cov;
        // The announced floors of the views' own evidence, averaged over the views.
        let floors: Vec<[f64; 2]> = views.iter().filter_map(|v| v.sigma_floor).collect();
        if floors.len() == views.len() {
            let mut fl = [0.0; 2];
            for (a, v) in fl.iter_mut().enumerate().take(self.p()) {
                *v = (floors.iter().map(|f| f[a] * f[a]).sum::<f64>() / (n * n)).sqrt();
            }
            cov = floor_covariance(&cov, &fl);
        }
        // Each keyframe carries its share of the joint information.
        let info = cov.clone().try_inverse().unwrap_or_else(|| DMatrix::zeros(self.p(), self.p())) / n;
        self.intr = Some(([l, r.estimate.distortion], cov));
        for (view, est) in views.into_iter().zip(&r.estimate.views) {
            let up = est.up_in_camera;
            self.bins.insert(self.bin_of(&up));
            self.keyframes.push(Keyframe { view, up, info: info.clone() });
            self.last_up = Some(up);
        }
        self.history.push([l, r.estimate.distortion]);
        Ok(FrameDecision::Bootstrap)
    }

    /// Process one frame.
    pub fn push(&mut self, obs: &crate::FieldObservation) -> Result<FrameResult, Error> {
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
        let mut view = fields::prepare(obs, principal_point(&self.cfg.base, obs.image_width, obs.image_height))?;
        // The focal σ floor reports a lone view honestly; the stream's agreement between views
        // decides between readings instead (see `FieldObservation::focal_sigma_floor`), and a
        // one-view bootstrap must not widen the gate for it.
        view.focal_floor = 0.0;
        self.image = Some((obs.image_width, obs.image_height));
        self.frames += 1;
        let stamp_ns = obs.stamp_ns;
        let Some((theta, cov)) = self.intr.clone() else {
            let d = self.bootstrap(view)?;
            return Ok(self.result(stamp_ns, d));
        };
        let st = self.st();
        let p = self.p();
        // Per-frame gravity with fixed intrinsics, from the last frame's gravity and level.
        let starts = [self.last_up, view.up_prior.map(|u| u.0), Some(up_from_roll_pitch(0.0, 0.0))];
        let mut best: Option<(State, f64)> = None;
        for u0 in starts.into_iter().flatten() {
            let s0 = State { ups: vec![u0], l: theta[0], k: theta[1] };
            let (s, c, _, _) = st.lm(std::slice::from_ref(&view), s0, self.cfg.per_frame_iterations, true);
            if best.as_ref().is_none_or(|b| c < b.1) {
                best = Some((s, c));
            }
        }
        let Some((state, _)) = best else {
            return Ok(self.result(stamp_ns, FrameDecision::NotObservable { reason: "no start".into() }));
        };
        let up = state.ups[0];
        self.last_up = Some(up);
        // The frame's own intrinsics: a damped LM on this frame alone from the current
        // estimate (an undamped Gauss–Newton step runs far along the thin (log f, k) valley of
        // one view's fields: real chessboard views stepped 0.3 in log f while agreeing to 1 %,
        // which the gate read as a zoom), and the sandwich covariance of its (2 + p) problem
        // at that optimum (at the fixed-intrinsics state a zoomed frame's residuals are large
        // and its covariance meaningless), raised to the frame's announced floor.
        let (alone, _, _, _) = st.lm(std::slice::from_ref(&view), state.clone(), FRAME_ALONE_ITERATIONS, false);
        let at = if alone.l.is_finite() && alone.k.is_finite() && alone.ups[0].iter().all(|v| v.is_finite()) {
            alone
        } else {
            state.clone()
        };
        let (_, bread, meat, _) = st.joint_matrices(std::slice::from_ref(&view), &at);
        let Some(bi) = bread.clone().lu().try_inverse() else {
            return Ok(self.result_with(stamp_ns, up, FrameDecision::Tracked { info_gain: 0.0 }));
        };
        let sigma_frame = &bi * &meat * &bi;
        let mut sigma_n = sigma_frame.view((2, 2), (p, p)).into_owned();
        if let Some(fl) = view.sigma_floor {
            sigma_n = floor_covariance(&sigma_n, &fl);
        }
        let delta = DVector::from_fn(p, |i, _| if i == 0 { at.l - theta[0] } else { at.k - theta[1] });
        let d2 = (sigma_n.clone() + &cov).lu().solve(&delta).map_or(f64::INFINITY, |x| delta.dot(&x));
        let threshold = CHI2_99[p - 1];
        if d2 > threshold {
            self.rejections += 1;
            self.refused.push(view);
            if self.rejections >= self.cfg.reset_after_rejections {
                let run = std::mem::take(&mut self.refused);
                self.reset();
                self.resets += 1;
                let _ = self.bootstrap_many(run)?;
                return Ok(self.result(stamp_ns, FrameDecision::Reset { d2 }));
            }
            return Ok(self.result_with(stamp_ns, up, FrameDecision::GateRejected { d2, threshold }));
        }
        let lam = cov.clone().try_inverse().unwrap_or_else(|| DMatrix::zeros(p, p));
        let s_n = sigma_n.clone().try_inverse().unwrap_or_else(|| DMatrix::zeros(p, p));
        let post = &lam + &s_n;
        let info_gain = logdet(&post) - logdet(&lam);
        if info_gain.is_nan() || info_gain <= NEGLIGIBLE_INFO_GAIN || !view.has_latitude {
            // No intrinsics evidence (e.g. an up field only; with a distortion model its
            // curvature carries a little on k, but its vertical and pitch still rest on the
            // current focal length): it can neither confirm nor contradict the estimate, so it
            // does not clear a run of gate rejections and is never a keyframe.
            return Ok(self.result_with(stamp_ns, up, FrameDecision::Tracked { info_gain }));
        }
        self.rejections = 0;
        self.refused.clear();
        let bin = self.bin_of(&up);
        let new_bin = !self.bins.contains(&bin);
        if !(info_gain > self.cfg.info_gain_threshold || new_bin) {
            return Ok(self.result_with(stamp_ns, up, FrameDecision::Tracked { info_gain }));
        }
        // Information-weighted fusion of the frame's evidence into the running estimate.
        let post_cov = post.clone().try_inverse().unwrap_or(cov.clone());
        let upd = &post_cov * (&s_n * &delta);
        let mut th = theta;
        for a in 0..p {
            th[a] += upd[a];
        }
        self.intr = Some((th, post_cov));
        self.bins.insert(bin);
        self.keyframes.push(Keyframe { view, up, info: s_n });
        if self.keyframes.len() > self.cfg.max_keyframes {
            self.marginalise_weakest();
        }
        self.since_joint += 1;
        if self.since_joint >= self.cfg.joint_every {
            self.joint(self.cfg.joint_iterations)?;
        }
        if let Some((t, _)) = &self.intr {
            self.history.push(*t);
        }
        Ok(self.result_with(stamp_ns, up, FrameDecision::Keyframe { info_gain, new_bin }))
    }

    /// Drop the keyframe with the smallest information and fold it into the prior
    /// (Gaussian at the current estimate: views couple only through the intrinsics).
    fn marginalise_weakest(&mut self) {
        let Some((i, _)) =
            self.keyframes.iter().enumerate().map(|(i, k)| (i, logdet(&k.info))).min_by(|a, b| a.1.total_cmp(&b.1))
        else {
            return;
        };
        let kf = self.keyframes.remove(i);
        let Some((theta, _)) = &self.intr else { return };
        let mut info = [[0.0; 2]; 2];
        for a in 0..kf.info.nrows() {
            for b in 0..kf.info.ncols() {
                info[a][b] = kf.info[(a, b)];
            }
        }
        self.prior = merge_priors(self.prior, Some((*theta, info)));
        self.marginalised += 1;
    }

    /// Joint LM over the window and the marginalisation prior.
    fn joint(&mut self, iterations: usize) -> Result<Option<Report>, Error> {
        let (Some((w, h)), Some((theta, _))) = (self.image, self.intr.clone()) else { return Ok(None) };
        let views: Vec<View> = self.keyframes.iter().map(|k| k.view.clone()).collect();
        let start = State { ups: self.keyframes.iter().map(|k| k.up).collect(), l: theta[0], k: theta[1] };
        let cfg = Config { refine_loss: None, ..self.cfg.base.clone() };
        let r = solve_views(&cfg, &views, w, h, Some(start), self.prior, iterations)?;
        self.since_joint = 0;
        if let (Some(f), Some(cov)) = (r.estimate.focal_px, self.intr_cov(&r)) {
            self.intr = Some(([f.ln(), r.estimate.distortion], cov));
            for (k, v) in self.keyframes.iter_mut().zip(&r.estimate.views) {
                k.up = v.up_in_camera;
            }
        }
        Ok(Some(r))
    }

    fn result(&self, stamp_ns: i64, decision: FrameDecision) -> FrameResult {
        match self.last_up {
            Some(u) if !matches!(decision, FrameDecision::NotObservable { .. }) => {
                self.result_with(stamp_ns, u, decision)
            }
            _ => FrameResult { stamp_ns, gravity_in_camera: None, roll_rad: f64::NAN, pitch_rad: f64::NAN, decision },
        }
    }

    fn result_with(&self, stamp_ns: i64, up: Vector3<f64>, decision: FrameDecision) -> FrameResult {
        let (roll, pitch) = roll_pitch_from_up(&up);
        FrameResult { stamp_ns, gravity_in_camera: Some(-up), roll_rad: roll, pitch_rad: pitch, decision }
    }

    /// Progress and convergence.
    pub fn progress(&self) -> StreamProgress {
        let h = self.image.map_or(1.0, |i| i.1 as f64);
        let pitches: Vec<f64> = self.keyframes.iter().map(|k| roll_pitch_from_up(&k.up).1.to_degrees()).collect();
        let span = pitches.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
            - pitches.iter().cloned().fold(f64::INFINITY, f64::min);
        let span = if span.is_finite() { span } else { 0.0 };
        let mut out = StreamProgress {
            frames: self.frames,
            keyframes: self.keyframes.len(),
            marginalised: self.marginalised,
            resets: self.resets,
            focal_px: None,
            sigma_focal_px: None,
            sigma_vfov_deg: None,
            distortion: None,
            pitch_span_deg: span,
            converged: false,
            message: "waiting for a frame that determines the intrinsics".into(),
        };
        let Some((theta, cov)) = &self.intr else { return out };
        let f = theta[0].exp();
        let sl = cov[(0, 0)].max(0.0).sqrt();
        let sf = f * sl;
        let svfov = (4.0 * h / (4.0 * f * f + h * h)) * sf;
        out.focal_px = Some(f);
        out.sigma_focal_px = Some(sf);
        out.sigma_vfov_deg = Some(svfov.to_degrees());
        out.distortion = (self.p() == 2).then_some(theta[1]);
        let mut missing = Vec::new();
        if sf / f >= self.cfg.converged_rel_focal {
            missing.push(format!("sigma_f/f {:.4} >= {}", sf / f, self.cfg.converged_rel_focal));
        }
        if svfov.to_degrees() >= self.cfg.converged_vfov_deg {
            missing.push(format!("sigma_vfov {:.3} deg >= {}", svfov.to_degrees(), self.cfg.converged_vfov_deg));
        }
        if self.p() == 2 && cov[(1, 1)].max(0.0).sqrt() >= self.cfg.converged_distortion {
            missing.push(format!("sigma_k {:.4} >= {}", cov[(1, 1)].sqrt(), self.cfg.converged_distortion));
        }
        if self.keyframes.len() < self.cfg.min_keyframes || span < self.cfg.min_pitch_span_deg {
            missing.push(format!(
                "{} keyframes over {span:.1} deg of pitch (need {} over {} deg)",
                self.keyframes.len(),
                self.cfg.min_keyframes,
                self.cfg.min_pitch_span_deg
            ));
        }
        let recent = &self.history[self.history.len().saturating_sub(self.cfg.drift_window)..];
        let drift = recent.iter().map(|t| (t[0] - theta[0]).abs()).fold(0.0, f64::max);
        if self.history.len() < self.cfg.drift_window.min(self.cfg.min_keyframes) || drift > self.cfg.drift_sigmas * sl
        {
            missing.push(format!(
                "log-focal drift {drift:.2e} over the last {} keyframes > {} sigma",
                recent.len(),
                self.cfg.drift_sigmas
            ));
        }
        out.converged = missing.is_empty();
        out.message = if out.converged { "converged".into() } else { missing.join("; ") };
        out
    }

    /// Joint solve over the keyframe window and the marginalisation prior.
    pub fn solve(&self) -> Result<Report, Error> {
        let (w, h) = self.image.ok_or(Error::NoViews)?;
        let (theta, _) = self.intr.clone().ok_or(Error::NoViews)?;
        let views: Vec<View> = self.keyframes.iter().map(|k| k.view.clone()).collect();
        let start = State { ups: self.keyframes.iter().map(|k| k.up).collect(), l: theta[0], k: theta[1] };
        solve_views(&self.cfg.base, &views, w, h, Some(start), self.prior, self.cfg.base.max_iterations)
    }
}
