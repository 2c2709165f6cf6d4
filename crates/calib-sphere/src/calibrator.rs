//! Scene collection for a node: stillness, sweep accumulation, acceptance, progress, solve.
use std::collections::BTreeMap;
use std::fmt;

use calib_core::camera::CameraModel;
use nalgebra::{Isometry3, Matrix6, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::detect::{DetectorConfig, ImageDetection, ImageRejection, detect_sphere};
use crate::error::SphereError;
use crate::extrinsic::{CenterPair, ExtrinsicConfig, InitMethod, LeaveOneOut, SceneResidual, solve_extrinsic};
use crate::image::Image;
use crate::lidar::{LidarConfig, LidarDetection, LidarRejection, Sweep, detect_lidar_sphere, refit_center};
use calib_core::lm::Termination;

/// Settings of the calibrator. `radius_m` overrides the radius of the detector configs.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    /// Sphere radius, m.
    pub radius_m: f64,
    /// Image detector settings.
    pub detector: DetectorConfig,
    /// LiDAR detector settings.
    pub lidar: LidarConfig,
    /// Extrinsic solver settings.
    pub extrinsic: ExtrinsicConfig,
    /// A scene is still while the image centre moves less than this from its first image, px.
    pub still_px: f64,
    /// LiDAR stillness: the ball centres fitted on the first and on the second half of a
    /// scene's sweeps may differ by at most this, m (scenes of 2 or more sweeps).
    pub lidar_still_m: f64,
    /// Minimum sweeps accumulated before a streamed scene is closed.
    pub min_sweeps_per_scene: usize,
    /// A streamed scene is closed automatically after this many sweeps.
    pub max_sweeps_per_scene: usize,
    /// A new scene must be this far from every accepted one (LiDAR centres), m.
    pub min_scene_separation_m: f64,
    /// Ready gate: accepted scenes.
    pub min_scenes_ready: usize,
    /// Ready gate: image quadrants with at least one scene (0..4).
    pub min_quadrants_ready: usize,
    /// Ready gate: depth span of the accepted scenes, m.
    pub min_depth_span_m: f64,
    /// Largest distance between the camera and the LiDAR origin, m: the image depth (from the
    /// apparent size) and the LiDAR range of a scene may differ by this plus 30 %.
    pub max_lever_arm_m: f64,
    /// Seed of the internal RNG (RANSAC), for determinism.
    pub seed: u64,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            radius_m: 0.1,
            detector: DetectorConfig::default(),
            lidar: LidarConfig::default(),
            extrinsic: ExtrinsicConfig::default(),
            still_px: 3.0,
            lidar_still_m: 0.02,
            min_sweeps_per_scene: 10,
            max_sweeps_per_scene: 400,
            min_scene_separation_m: 0.1,
            min_scenes_ready: 8,
            min_quadrants_ready: 4,
            min_depth_span_m: 1.0,
            max_lever_arm_m: 0.3,
            seed: 0,
        }
    }
}

/// One input of [`Calibrator::push`]. Time comes inside (seconds, any epoch).
#[derive(Clone, Debug)]
pub enum Observation {
    /// A camera image.
    Image {
        /// Stamp, s.
        stamp_s: f64,
        /// The image.
        image: Image,
    },
    /// A LiDAR sweep.
    Sweep {
        /// Stamp, s.
        stamp_s: f64,
        /// The sweep.
        sweep: Sweep,
    },
    /// Close the current scene now (end of a bag, operator request).
    EndScene {
        /// Stamp, s.
        stamp_s: f64,
    },
    /// A complete scene at once (offline data: one image and its sweeps).
    Scene {
        /// Stamp, s.
        stamp_s: f64,
        /// The image.
        image: Image,
        /// Static sweeps of the scene.
        sweeps: Vec<Sweep>,
    },
}

/// What happened to an accepted input.
#[derive(Clone, Debug, PartialEq)]
pub enum Accepted {
    /// Buffered into the current scene.
    Buffered {
        /// Sweeps in the current scene.
        sweeps: usize,
    },
    /// Nothing to do (a sweep with no open scene, an EndScene with nothing open).
    Ignored,
    /// A scene was accepted.
    Scene {
        /// Index among accepted scenes.
        index: usize,
        /// Stamp of the scene, s.
        stamp_s: f64,
    },
}

/// Why a scene (or image) was rejected.
#[derive(Clone, Debug, PartialEq)]
pub enum RejectReason {
    /// Image side.
    Image(ImageRejection),
    /// LiDAR side.
    Lidar(LidarRejection),
    /// The ball moved while sweeps were accumulated.
    NotStill {
        /// Image centre motion, px.
        moved_px: f64,
    },
    /// The ball moved in the LiDAR while sweeps were accumulated.
    LidarNotStill {
        /// Distance between the centres of the first and second half of the sweeps, m.
        moved_m: f64,
        /// Limit, m.
        max_m: f64,
    },
    /// Too few sweeps accumulated.
    TooFewSweeps {
        /// Got.
        got: usize,
        /// Needed.
        min: usize,
    },
    /// Too close to an accepted scene.
    Duplicate {
        /// Index of the accepted scene.
        of: usize,
        /// Distance, m.
        distance_m: f64,
    },
    /// The image and LiDAR centres cannot be the same ball (depth disagreement).
    DepthMismatch {
        /// Image depth from size, m.
        image_m: f64,
        /// LiDAR range, m.
        lidar_m: f64,
    },
}

impl RejectReason {
    /// Short stable key for counting.
    pub fn key(&self) -> &'static str {
        match self {
            RejectReason::Image(r) => r.key(),
            RejectReason::Lidar(r) => r.key(),
            RejectReason::NotStill { .. } => "scene: ball moved",
            RejectReason::LidarNotStill { .. } => "scene: ball moved in the LiDAR",
            RejectReason::TooFewSweeps { .. } => "scene: too few sweeps",
            RejectReason::Duplicate { .. } => "scene: same position as an accepted scene",
            RejectReason::DepthMismatch { .. } => "scene: image and LiDAR depths disagree",
        }
    }
}

impl fmt::Display for RejectReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RejectReason::Image(r) => write!(f, "{r}"),
            RejectReason::Lidar(r) => write!(f, "{r}"),
            RejectReason::NotStill { moved_px } => write!(f, "{}: {moved_px:.1} px", self.key()),
            RejectReason::LidarNotStill { moved_m, max_m } => {
                write!(f, "{}: {moved_m:.3} m > {max_m} m between the two halves of the sweeps", self.key())
            }
            RejectReason::TooFewSweeps { got, min } => write!(f, "{}: {got} < {min}", self.key()),
            RejectReason::Duplicate { of, distance_m } => {
                write!(f, "{} {of} ({distance_m:.3} m)", self.key())
            }
            RejectReason::DepthMismatch { image_m, lidar_m } => {
                write!(f, "{}: {image_m:.2} m vs {lidar_m:.2} m", self.key())
            }
        }
    }
}

/// A rejected input, with its reason.
#[derive(Clone, Debug, PartialEq)]
pub struct Rejected {
    /// Stamp, s.
    pub stamp_s: f64,
    /// Why.
    pub reason: RejectReason,
}

/// An accepted scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// Stamp, s.
    pub stamp_s: f64,
    /// Image detection.
    pub image: ImageDetection,
    /// LiDAR detection.
    pub lidar: LidarDetection,
    /// Sweeps accumulated.
    pub sweeps: usize,
}

/// Collection progress.
#[derive(Clone, Debug, PartialEq)]
pub struct Progress {
    /// Accepted scenes.
    pub scenes_accepted: usize,
    /// Rejections by reason key (sorted by key).
    pub rejections: BTreeMap<&'static str, usize>,
    /// Accepted scenes per image quadrant [top-left, top-right, bottom-left, bottom-right].
    pub quadrant_counts: [usize; 4],
    /// Depth range of accepted scenes (image side), m; `None` before the first scene.
    pub depth_range_m: Option<(f64, f64)>,
    /// Sweeps in the open scene (0 if none).
    pub open_scene_sweeps: usize,
    /// True when the ready gate passes.
    pub ready: bool,
    /// What the gate still misses, for an operator.
    pub missing: Vec<String>,
}

/// Result of [`Calibrator::solve`].
#[derive(Clone, Debug)]
pub struct Report {
    /// `p_camera = camera_from_lidar * p_lidar`.
    pub camera_from_lidar: Isometry3<f64>,
    /// Covariance of the right-perturbation tangent `[rho; phi]` (m, rad).
    pub covariance: Matrix6<f64>,
    /// Std of the translation, m.
    pub std_translation_m: Vector3<f64>,
    /// Std of the rotation vector, rad.
    pub std_rotation_rad: Vector3<f64>,
    /// RMS reprojection error, px.
    pub reprojection_rms_px: f64,
    /// Reduced chi-square.
    pub chi2_reduced: f64,
    /// Per-scene residuals (index into the accepted scenes).
    pub scenes: Vec<SceneResidual>,
    /// Scenes used.
    pub used: usize,
    /// Accepted scenes removed by the solver as outliers.
    pub rejected_by_solver: usize,
    /// Inputs rejected during collection.
    pub rejected_in_collection: usize,
    /// Leave-one-out spread.
    pub leave_one_out: Option<LeaveOneOut>,
    /// Termination of the final LM.
    pub termination: Termination,
    /// The initialiser whose pose started the LM (EPnP or Kabsch).
    pub init_method: InitMethod,
    /// Mean free radius of the LiDAR spheres, m (a check of the configured radius).
    pub mean_free_radius_m: f64,
    /// Whether the ready gate passed when solving (if not, `missing` says why).
    pub ready: bool,
    /// What the gate missed.
    pub missing: Vec<String>,
}

struct OpenScene {
    stamp_s: f64,
    image: ImageDetection,
    sweeps: Vec<Sweep>,
}

/// The sphere-target calibrator.
pub struct Calibrator<C: CameraModel> {
    cfg: Config,
    camera: C,
    rng: ChaCha8Rng,
    scenes: Vec<Scene>,
    open: Option<OpenScene>,
    rejections: BTreeMap<&'static str, usize>,
    rejected_total: usize,
}

impl<C: CameraModel> Calibrator<C> {
    /// Validates the configuration.
    pub fn new(mut cfg: Config, camera: C) -> Result<Self, SphereError> {
        cfg.detector.radius_m = cfg.radius_m;
        cfg.lidar.radius_m = cfg.radius_m;
        cfg.detector.validate()?;
        cfg.lidar.validate()?;
        if !(cfg.lidar_still_m > 0.0) {
            return Err(SphereError::InvalidConfig {
                field: "lidar_still_m",
                value: cfg.lidar_still_m,
                why: "must be > 0",
            });
        }
        if !(cfg.still_px > 0.0) {
            return Err(SphereError::InvalidConfig { field: "still_px", value: cfg.still_px, why: "must be > 0" });
        }
        if cfg.max_sweeps_per_scene < cfg.min_sweeps_per_scene.max(1) {
            return Err(SphereError::InvalidConfig {
                field: "max_sweeps_per_scene",
                value: cfg.max_sweeps_per_scene as f64,
                why: "must be >= min_sweeps_per_scene and >= 1",
            });
        }
        let rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        if !(cfg.max_lever_arm_m >= 0.0) {
            return Err(SphereError::InvalidConfig {
                field: "max_lever_arm_m",
                value: cfg.max_lever_arm_m,
                why: "must be >= 0",
            });
        }
        Ok(Self { cfg, camera, rng, scenes: Vec::new(), open: None, rejections: BTreeMap::new(), rejected_total: 0 })
    }

    /// The camera model.
    pub fn camera(&self) -> &C {
        &self.camera
    }

    /// Accepted scenes so far.
    pub fn scenes(&self) -> &[Scene] {
        &self.scenes
    }

    fn reject(&mut self, stamp_s: f64, reason: RejectReason) -> Rejected {
        *self.rejections.entry(reason.key()).or_insert(0) += 1;
        self.rejected_total += 1;
        Rejected { stamp_s, reason }
    }

    /// Feeds one observation.
    pub fn push(&mut self, obs: Observation) -> Result<Accepted, Rejected> {
        match obs {
            Observation::Scene { stamp_s, image, sweeps } => {
                let det = detect_sphere(&image, &self.camera, &self.cfg.detector, &mut self.rng)
                    .map_err(|e| self.reject(stamp_s, RejectReason::Image(e)))?;
                self.finish(OpenScene { stamp_s, image: det, sweeps }, 1)
            }
            Observation::Image { stamp_s, image } => {
                let det = detect_sphere(&image, &self.camera, &self.cfg.detector, &mut self.rng);
                match det {
                    Err(e) => {
                        // The ball left (or is hidden): close an open scene first.
                        let closed = self.close_open();
                        let rej = self.reject(stamp_s, RejectReason::Image(e));
                        match closed {
                            Some(Ok(a)) => Ok(a),
                            _ => Err(rej),
                        }
                    }
                    Ok(d) => {
                        let moved = self.open.as_ref().map(|o| (o.image.center_px - d.center_px).norm());
                        match moved {
                            Some(m) if m <= self.cfg.still_px => {
                                Ok(Accepted::Buffered { sweeps: self.open.as_ref().map_or(0, |o| o.sweeps.len()) })
                            }
                            Some(m) => {
                                // Moved: the sweeps so far belong to the old position.
                                let closed = self.close_open();
                                self.open = Some(OpenScene { stamp_s, image: d, sweeps: Vec::new() });
                                match closed {
                                    Some(r) => r,
                                    None => Err(self.reject(stamp_s, RejectReason::NotStill { moved_px: m })),
                                }
                            }
                            None => {
                                self.open = Some(OpenScene { stamp_s, image: d, sweeps: Vec::new() });
                                Ok(Accepted::Buffered { sweeps: 0 })
                            }
                        }
                    }
                }
            }
            Observation::Sweep { sweep, .. } => {
                let Some(open) = self.open.as_mut() else {
                    return Ok(Accepted::Ignored);
                };
                open.sweeps.push(sweep);
                let n = open.sweeps.len();
                if n >= self.cfg.max_sweeps_per_scene {
                    return self.close_open().unwrap_or(Ok(Accepted::Ignored));
                }
                Ok(Accepted::Buffered { sweeps: n })
            }
            Observation::EndScene { .. } => self.close_open().unwrap_or(Ok(Accepted::Ignored)),
        }
    }

    fn close_open(&mut self) -> Option<Result<Accepted, Rejected>> {
        let open = self.open.take()?;
        let min = self.cfg.min_sweeps_per_scene.max(1);
        Some(self.finish(open, min))
    }

    fn finish(&mut self, open: OpenScene, min_sweeps: usize) -> Result<Accepted, Rejected> {
        let stamp_s = open.stamp_s;
        if open.sweeps.len() < min_sweeps {
            let got = open.sweeps.len();
            return Err(self.reject(stamp_s, RejectReason::TooFewSweeps { got, min: min_sweeps }));
        }
        let lid = detect_lidar_sphere(&open.sweeps, &self.cfg.lidar, &mut self.rng)
            .map_err(|e| self.reject(stamp_s, RejectReason::Lidar(e)))?;
        // Stillness in the LiDAR: the image decides when a scene starts and ends, but the ball
        // may still swing or roll; compare the centres of the two halves of the sweeps.
        if open.sweeps.len() >= 2 {
            let half = open.sweeps.len() / 2;
            let a = refit_center(&open.sweeps[..half], &lid.center_m, &self.cfg.lidar);
            let b = refit_center(&open.sweeps[half..], &lid.center_m, &self.cfg.lidar);
            if let (Some(a), Some(b)) = (a, b) {
                let moved_m = (a - b).norm();
                if moved_m > self.cfg.lidar_still_m {
                    let max_m = self.cfg.lidar_still_m;
                    return Err(self.reject(stamp_s, RejectReason::LidarNotStill { moved_m, max_m }));
                }
            }
        }
        let image_m = open.image.center_cam_m.norm();
        let lidar_m = lid.center_m.norm();
        // Both depths are to the ball centre from sensors a few decimetres apart; 30 % covers
        // the depth-from-size error and any lever arm of a calibration rig.
        if (image_m - lidar_m).abs() > 0.3 * lidar_m + self.cfg.max_lever_arm_m {
            return Err(self.reject(stamp_s, RejectReason::DepthMismatch { image_m, lidar_m }));
        }
        for (i, s) in self.scenes.iter().enumerate() {
            let d = (s.lidar.center_m - lid.center_m).norm();
            if d < self.cfg.min_scene_separation_m {
                return Err(self.reject(stamp_s, RejectReason::Duplicate { of: i, distance_m: d }));
            }
        }
        self.scenes.push(Scene { stamp_s, image: open.image, lidar: lid, sweeps: open.sweeps.len() });
        Ok(Accepted::Scene { index: self.scenes.len() - 1, stamp_s })
    }

    /// Collection progress and the ready gate.
    pub fn progress(&self) -> Progress {
        self.progress_with_pending(0)
    }

    /// Progress where the scene-count part of the gate also counts `pending` scenes that are
    /// still being collected (a node closes them before it solves).
    pub fn progress_with_pending(&self, pending: usize) -> Progress {
        let mut q = [0usize; 4];
        let pin = self.camera.pinhole();
        for s in &self.scenes {
            q[quadrant_of(&s.image.center_px, pin.cx, pin.cy)] += 1;
        }
        let depths: Vec<f64> = self.scenes.iter().map(|s| s.image.center_cam_m.norm()).collect();
        let range = if depths.is_empty() {
            None
        } else {
            Some((
                depths.iter().copied().fold(f64::INFINITY, f64::min),
                depths.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            ))
        };
        let mut missing = Vec::new();
        if self.scenes.len() + pending < self.cfg.min_scenes_ready {
            missing.push(format!("{} of {} scenes accepted", self.scenes.len(), self.cfg.min_scenes_ready));
        }
        let quads = q.iter().filter(|&&c| c > 0).count();
        if quads < self.cfg.min_quadrants_ready {
            let names = ["top-left", "top-right", "bottom-left", "bottom-right"];
            let empty: Vec<&str> = (0..4).filter(|&i| q[i] == 0).map(|i| names[i]).collect();
            missing.push(format!("image quadrants without a scene: {}", empty.join(", ")));
        }
        let span = range.map_or(0.0, |(a, b)| b - a);
        if span < self.cfg.min_depth_span_m {
            missing
                .push(format!("depth span {span:.2} m < {} m: add near and far positions", self.cfg.min_depth_span_m));
        }
        Progress {
            scenes_accepted: self.scenes.len(),
            rejections: self.rejections.clone(),
            quadrant_counts: q,
            depth_range_m: range,
            open_scene_sweeps: self.open.as_ref().map_or(0, |o| o.sweeps.len()),
            ready: missing.is_empty(),
            missing,
        }
    }

    /// Solves the extrinsic from the accepted scenes. `Err` for too few, collinear or
    /// immobile scenes; a gate that has not passed is reported in `ready` / `missing`.
    pub fn solve(&self) -> Result<Report, SphereError> {
        let pairs: Vec<CenterPair> = self
            .scenes
            .iter()
            .map(|s| CenterPair {
                lidar_m: s.lidar.center_m,
                lidar_cov: s.lidar.center_cov,
                image_normalised: s.image.center_normalised,
                image_normalised_cov: s.image.center_normalised_cov,
                image_px: s.image.center_px,
                camera_m: s.image.center_cam_m,
            })
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(self.cfg.seed ^ 0x5eed);
        let sol = solve_extrinsic(&pairs, &self.camera, &self.cfg.extrinsic, &mut rng)?;
        let p = self.progress();
        let mean_free_radius_m =
            self.scenes.iter().map(|s| s.lidar.free_radius_m).sum::<f64>() / self.scenes.len().max(1) as f64;
        Ok(Report {
            camera_from_lidar: sol.camera_from_lidar,
            covariance: sol.covariance,
            std_translation_m: sol.std_translation_m,
            std_rotation_rad: sol.std_rotation_rad,
            reprojection_rms_px: sol.reprojection_rms_px,
            chi2_reduced: sol.chi2_reduced,
            scenes: sol.scenes,
            used: sol.used,
            rejected_by_solver: sol.rejected,
            rejected_in_collection: self.rejected_total,
            leave_one_out: sol.leave_one_out,
            termination: sol.termination,
            init_method: sol.init_method,
            mean_free_radius_m,
            ready: p.ready,
            missing: p.missing,
        })
    }
}

/// Image quadrant helper for overlays: which quadrant a pixel is in, relative to `(cx, cy)`.
pub fn quadrant_of(px: &Vector2<f64>, cx: f64, cy: f64) -> usize {
    ((px.y >= cy) as usize) * 2 + (px.x >= cx) as usize
}
