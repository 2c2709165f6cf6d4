//! The estimator: `Config`, `Calibrator::new/push/progress/solve`, `Report`.

use crate::Error;
use crate::direct::{DirectConfig, ResidualStats, register_direct};
use crate::extract::{ExtractConfig, ExtractFailure, WorldBox, auto_target_box, extract_target_and_ground};
use crate::mathx::{rot_rpy, vec_from_iso, wrap_angle};
use crate::observation::*;
use crate::refine::{SensorView, ground_offsets, ground_tilts, refine_relative, reject_inconsistent_ground};
use crate::registration::{RegistrationConfig, register};
use crate::solve::{AXIS_NAMES, SolveConfig, SolveOutput, ViewInput, obb_corners, solve_two_stage};
use crate::ukf::{self, InitialState, Measurement, State, StateCov, UkfConfig};
use nalgebra::{DMatrix, DVector, Isometry3, Matrix6, Vector3, Vector6};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Where the calibration target is.
#[derive(Debug, Clone, PartialEq)]
pub enum TargetRegion {
    /// A configured axis-aligned world box.
    Box(WorldBox),
    /// Found automatically: the structure standing above the ground plane seen by the most
    /// sweeps, at most `max_extent_m` across, grown by `margin_m`.
    Automatic {
        /// Largest horizontal extent of a target (m).
        max_extent_m: f64,
        /// Margin added around it (m).
        margin_m: f64,
    },
}

/// Calibration mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The vehicle drives past a static target; views do not need to overlap.
    Motion,
    /// Standing still with overlapping fields of view: direct registration between sensors.
    StaticOverlap {
        /// Sensor that holds the gauge (its extrinsic stays at its prior).
        reference: usize,
    },
}

/// Configuration. Units in the names; `Default` is a two-sensor front/rear rig.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// Initial `vehicle_from_lidar` per sensor; the number of sensors is its length.
    pub initial_vehicle_from_lidar: Vec<Isometry3<f64>>,
    /// Mode.
    pub mode: Mode,
    /// Target region (motion mode).
    pub target: TargetRegion,
    /// Per-sweep target extraction.
    pub extract: ExtractConfig,
    /// Rounds of joint registration + solve, each from the previous round's extrinsics, coarse
    /// to fine. The first round's `sigma0_m` is raised to the misregistration expected from the
    /// priors (`prior_rotation_std_rad` times the vehicle-target distance plus
    /// `prior_translation_std_m`) when that is larger.
    pub registration_rounds: Vec<RegistrationConfig>,
    /// Iterations of the sensor-level point-to-plane refinement of the sensor-to-sensor errors,
    /// run before the last two rounds (0: off; every round then solves everything).
    pub relative_refine_iterations: usize,
    /// Two-stage solve.
    pub solve: SolveConfig,
    /// Static overlapping mode.
    pub direct: DirectConfig,
    /// Vehicle-pose filter.
    pub ukf: UkfConfig,
    /// Most target sweeps per sensor used (evenly spaced).
    pub max_sweeps_per_sensor: usize,
    /// A sensor with fewer usable target sweeps is not calibrated: it is held at its initial
    /// value with a warning that names the count (a handful of views from one place does not
    /// determine six degrees of freedom; the registration would return a confident wrong pose).
    pub min_target_sweeps_per_sensor: usize,
    /// Most target points per sweep used (evenly strided).
    pub max_points_per_sweep: usize,
    /// A sweep inside a pose gap longer than this gets no pose (s).
    pub max_pose_gap_s: f64,
    /// Sweeps whose interpolated pose has a larger position std are rejected (m).
    pub max_pose_std_m: f64,
    /// Origin (lat deg, lon deg, alt m) of the local ENU frame for geodetic GNSS; `None`: the
    /// first fix.
    pub gnss_origin: Option<(f64, f64, f64)>,
    /// Prior std of the initial translations (m), reported for unobservable axes.
    pub prior_translation_std_m: f64,
    /// Prior std of the initial rotations (rad).
    pub prior_rotation_std_rad: f64,
    /// Views whose registration RMS exceeds this factor times the median are dropped.
    pub max_registration_rms_factor: f64,
    /// Ready gate: heading change needed (rad).
    pub ready_min_heading_change_rad: f64,
    /// Ready gate: sweeps with the target in view needed per sensor.
    pub ready_min_sweeps_in_view: usize,
    /// Seed of the internal RANSAC generator.
    pub seed: u64,
    /// Motion mode: a solve whose own checks flag it (the ground-tilt check, the ground-height
    /// check, the cross-check of the two relative solves) or find it suspect (a ground tilt
    /// below the flag's significance) is run again from its own result, at most this many
    /// times, until the checks pass (0: never; a suspicion is then only a warning). The first
    /// solve's flags stay in the report, and the change between the first and the last run
    /// joins the covariance.
    pub max_restarts: usize,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            initial_vehicle_from_lidar: vec![
                Isometry3::from_parts(Vector3::new(2.259, 0.0, 1.938).into(), rot_rpy(0.0, 10f64.to_radians(), 0.0)),
                Isometry3::from_parts(
                    Vector3::new(-0.399, 0.003, 2.098).into(),
                    rot_rpy(0.0, 10f64.to_radians(), std::f64::consts::PI),
                ),
            ],
            mode: Mode::Motion,
            target: TargetRegion::Automatic { max_extent_m: 4.0, margin_m: 0.5 },
            extract: ExtractConfig::default(),
            registration_rounds: default_rounds(),
            relative_refine_iterations: 10,
            solve: SolveConfig::default(),
            direct: DirectConfig::default(),
            ukf: UkfConfig::default(),
            max_sweeps_per_sensor: 60,
            min_target_sweeps_per_sensor: 5,
            max_points_per_sweep: 800,
            max_pose_gap_s: 0.5,
            max_pose_std_m: 0.3,
            gnss_origin: None,
            prior_translation_std_m: 0.2,
            prior_rotation_std_rad: 3f64.to_radians(),
            max_registration_rms_factor: 4.0,
            ready_min_heading_change_rad: 90f64.to_radians(),
            ready_min_sweeps_in_view: 10,
            seed: 0,
            max_restarts: 2,
        }
    }
}

/// Coarse to fine: translation-only EM twice (broad, then 0.3 m), full EM with a short
/// refinement, the point-to-plane
/// refinement, and again (the last preceded by the sensor-level refinement).
fn default_rounds() -> Vec<RegistrationConfig> {
    let base = RegistrationConfig::default();
    vec![
        RegistrationConfig {
            translation_only: true,
            iterations_isotropic: 30,
            iterations_refine: 0,
            max_points_per_view: 150,
            ..base.clone()
        },
        RegistrationConfig {
            translation_only: true,
            sigma0_m: 0.3,
            iterations_isotropic: 20,
            iterations_refine: 0,
            max_points_per_view: 200,
            ..base.clone()
        },
        RegistrationConfig {
            sigma0_m: 0.15,
            iterations_isotropic: 15,
            iterations_refine: 5,
            max_points_per_view: 400,
            ..base.clone()
        },
        RegistrationConfig { iterations_isotropic: 0, iterations_refine: 8, ..base.clone() },
        RegistrationConfig { iterations_isotropic: 0, iterations_refine: 8, ..base },
    ]
}

fn check(key: &'static str, v: f64, ok: bool, expected: &'static str) -> Result<(), Error> {
    if ok && v.is_finite() { Ok(()) } else { Err(Error::BadConfig { key, value: v, expected }) }
}

impl Config {
    fn validate(&self) -> Result<(), Error> {
        let n = self.initial_vehicle_from_lidar.len();
        if n < 2 {
            return Err(Error::TooFewSensors { got: n });
        }
        if let Mode::StaticOverlap { reference } = self.mode {
            check("mode.reference", reference as f64, reference < n, "< number of sensors")?;
        }
        if self.registration_rounds.is_empty() {
            return Err(Error::BadConfig { key: "registration_rounds", value: 0.0, expected: "at least one round" });
        }
        for r in &self.registration_rounds {
            check("registration.sigma0_m", r.sigma0_m, r.sigma0_m > 0.0, "> 0")?;
            check(
                "registration.sigma_floor_m",
                r.sigma_floor_m,
                r.sigma_floor_m > 0.0 && r.sigma_floor_m <= r.sigma0_m,
                "(0, sigma0_m]",
            )?;
            check("registration.centre_spacing_m", r.centre_spacing_m, r.centre_spacing_m > 0.0, "> 0")?;
            check("registration.outlier_ratio", r.outlier_ratio, r.outlier_ratio >= 0.0, ">= 0")?;
        }
        let s = &self.solve;
        check("solve.max_rotation_rad", s.max_rotation_rad, s.max_rotation_rad > 0.0, "> 0")?;
        check("solve.max_translation_m", s.max_translation_m, s.max_translation_m > 0.0, "> 0")?;
        check("solve.registration_noise_m", s.registration_noise_m, s.registration_noise_m > 0.0, "> 0")?;
        check("solve.max_observable_std_m", s.max_observable_std_m, s.max_observable_std_m > 0.0, "> 0")?;
        let u = &self.ukf;
        check("ukf.alpha", u.alpha, u.alpha > 0.0 && u.alpha <= 1.0, "(0, 1]")?;
        check("ukf.max_step_s", u.max_step_s, u.max_step_s > 0.0, "> 0")?;
        check(
            "ukf.gate_probability",
            u.gate_probability,
            u.gate_probability > 0.0 && u.gate_probability < 1.0,
            "(0, 1)",
        )?;
        check("max_pose_gap_s", self.max_pose_gap_s, self.max_pose_gap_s > 0.0, "> 0")?;
        check("max_pose_std_m", self.max_pose_std_m, self.max_pose_std_m > 0.0, "> 0")?;
        check("max_sweeps_per_sensor", self.max_sweeps_per_sensor as f64, self.max_sweeps_per_sensor >= 2, ">= 2")?;
        check(
            "min_target_sweeps_per_sensor",
            self.min_target_sweeps_per_sensor as f64,
            self.min_target_sweeps_per_sensor >= 2,
            ">= 2",
        )?;
        check("max_points_per_sweep", self.max_points_per_sweep as f64, self.max_points_per_sweep >= 10, ">= 10")?;
        check("max_restarts", self.max_restarts as f64, self.max_restarts <= MAX_RESTARTS, "<= 5")?;
        if let TargetRegion::Box(b) = &self.target {
            let ok = (b.max - b.min).iter().all(|d| *d > 0.0);
            check("target.box", (b.max - b.min).min(), ok, "max > min on every axis")?;
        }
        Ok(())
    }
}

/// Counts of the input, by outcome.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct InputCounts {
    /// Sweeps accepted per sensor.
    pub sweeps: Vec<usize>,
    /// Motion measurements accepted.
    pub motion: usize,
    /// Non-finite points dropped from accepted sweeps.
    pub non_finite_points: usize,
    /// Sweeps with no finite point.
    pub empty_sweeps: usize,
    /// Observations with a non-finite time or value.
    pub bad_values: usize,
    /// Observations older than the previous one of their stream.
    pub out_of_order: usize,
    /// Sweeps of an unconfigured sensor.
    pub unknown_sensor: usize,
}

/// Coverage, observability and the ready gate, cheap enough to publish at a few Hz.
#[derive(Debug, Clone, PartialEq)]
pub struct Progress {
    /// Heading change covered so far (max - min of the unwrapped yaw, rad).
    pub heading_change_rad: f64,
    /// Sweeps per sensor.
    pub sweeps_per_sensor: Vec<usize>,
    /// Sweeps per sensor with the target in view (configured box only; `None` in automatic
    /// mode, where the target is found at solve time).
    pub sweeps_in_view: Option<Vec<usize>>,
    /// Directions expected to stay undetermined by the motion so far.
    pub expected_unobservable: Vec<String>,
    /// Whether `solve` is worth running.
    pub ready: bool,
    /// What is missing, in words a driver can act on.
    pub reasons: Vec<String>,
    /// Input counts.
    pub counts: InputCounts,
}

/// Why the solve stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Termination {
    /// Step or cost change below tolerance.
    Converged,
    /// The iteration cap was reached.
    IterationLimit,
}

/// Observability of the result.
#[derive(Debug, Clone, PartialEq)]
pub struct Observability {
    /// Common (sensor-to-vehicle) axes x, y, z, roll, pitch, yaw determined by the data.
    pub sensor_to_vehicle: [bool; 6],
    /// Per sensor, sensor-to-sensor axes (relative to the reference) determined by the data.
    pub sensor_to_sensor: Vec<[bool; 6]>,
    /// The undetermined directions in words; they are held at the initial value.
    pub held_at_prior: Vec<String>,
}

/// The estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    /// Corrected `vehicle_from_lidar` per sensor. Axes flagged unobservable keep the initial
    /// value.
    pub vehicle_from_lidar: Vec<Isometry3<f64>>,
    /// Reference sensor of the sensor-to-sensor transforms.
    pub reference: usize,
    /// `reference_from_lidar` per sensor.
    pub reference_from_lidar: Vec<Isometry3<f64>>,
    /// Covariance of each `vehicle_from_lidar`: left perturbation `[t (m), rotation vector (rad)]`
    /// in the vehicle frame; unobservable axes carry the prior variance.
    pub covariance: Vec<Matrix6<f64>>,
    /// Covariance of each `reference_from_lidar`, same chart.
    pub relative_covariance: Vec<Matrix6<f64>>,
    /// Observability.
    pub observability: Observability,
}

impl Estimate {
    /// Standard deviations of sensor `s`'s extrinsic: x, y, z (m), rx, ry, rz (rad).
    pub fn std(&self, s: usize) -> [f64; 6] {
        let mut out = [f64::NAN; 6];
        if let Some(c) = self.covariance.get(s) {
            for (i, o) in out.iter_mut().enumerate() {
                *o = c[(i, i)].max(0.0).sqrt();
            }
        }
        out
    }
}

/// Usage of the input at solve time.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Usage {
    /// Views used in the registration, per sensor.
    pub views_per_sensor: Vec<usize>,
    /// Sweeps with no vehicle pose (outside the covered span or in a gap), per sensor.
    pub no_pose: Vec<usize>,
    /// Sweeps whose pose was too uncertain, per sensor.
    pub pose_too_uncertain: Vec<usize>,
    /// Sweeps without the target in view, per sensor.
    pub target_not_in_view: Vec<usize>,
    /// Sweeps rejected by the ground / outlier / extent checks, per sensor.
    pub target_rejected: Vec<usize>,
    /// Views dropped for a poor registration residual.
    pub registration_outliers: usize,
    /// Motion measurements rejected by the filter's innovation gate.
    pub motion_gated: usize,
    /// Motion measurements used by the filter.
    pub motion_used: usize,
    /// Longest interval without a motion measurement (s).
    pub longest_pose_gap_s: f64,
    /// Input counts of `push`.
    pub input: InputCounts,
}

/// Residual statistics.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Residuals {
    /// RMS corner discrepancy between views before the solve (m), motion mode.
    pub pair_rms_initial_m: f64,
    /// After (m).
    pub pair_rms_final_m: f64,
    /// Median per-view point-to-plane RMS after the joint registration (m).
    pub registration_rms_m: f64,
    /// Static mode: point-to-plane residuals of each sensor against the others, before.
    pub direct_before: Vec<ResidualStats>,
    /// After.
    pub direct_after: Vec<ResidualStats>,
}

/// The result of `solve`.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// The estimate.
    pub estimate: Estimate,
    /// Residual statistics.
    pub residuals: Residuals,
    /// Used / rejected counts.
    pub usage: Usage,
    /// Why it stopped.
    pub termination: Termination,
    /// Target box used (world frame), motion mode.
    pub target_box: Option<WorldBox>,
    /// Things a person should know (weak geometry, missing sensors, gaps).
    pub warnings: Vec<String>,
    /// Motion mode: target points of the used sweeps in the world frame with the initial
    /// extrinsics, `(sensor, point)`, at most [`TARGET_POINTS_PER_VIEW`] per sweep (for
    /// pictures and a merged cloud; empty in static mode).
    pub target_points_initial: Vec<(usize, Vector3<f64>)>,
    /// The same points with the calibrated extrinsics.
    pub target_points_final: Vec<(usize, Vector3<f64>)>,
}

/// Most target points per sweep kept in [`Report::target_points_final`].
pub const TARGET_POINTS_PER_VIEW: usize = 300;

/// A sweep's vehicle pose, its extracted target points and the ground near them (world).
type PosedTarget = (Isometry3<f64>, Vec<Vector3<f64>>, Vec<Vector3<f64>>);

/// At most `cap` points of `pts`, evenly strided.
fn thin(pts: &[Vector3<f64>], cap: usize) -> Vec<Vector3<f64>> {
    pts.iter().step_by(pts.len().div_ceil(cap.max(1)).max(1)).copied().collect()
}

/// Clears the ground of the views whose ground is not credible ([`reject_inconsistent_ground`]).
fn clean_ground(per_sensor: &mut [Vec<PosedTarget>]) {
    let n = per_sensor.len();
    let mut sensors = Vec::new();
    let mut grounds = Vec::new();
    for (s, v) in per_sensor.iter_mut().enumerate() {
        for e in v.iter_mut() {
            sensors.push(s);
            grounds.push(std::mem::take(&mut e.2));
        }
    }
    reject_inconsistent_ground(&sensors, &mut grounds, n);
    let mut it = grounds.into_iter();
    for v in per_sensor.iter_mut() {
        for e in v.iter_mut() {
            e.2 = it.next().unwrap_or_default();
        }
    }
}

/// The same for sensor-level views.
fn clean_ground_views(sv: &mut [SensorView], n: usize) {
    let sensors: Vec<usize> = sv.iter().map(|v| v.sensor).collect();
    let mut grounds: Vec<Vec<Vector3<f64>>> = sv.iter_mut().map(|v| std::mem::take(&mut v.ground_pts)).collect();
    reject_inconsistent_ground(&sensors, &mut grounds, n);
    for (v, g) in sv.iter_mut().zip(grounds) {
        v.ground_pts = g;
    }
}

/// Source indices for the filter's gate statistics.
const SRC_POSE: usize = 0;
const SRC_ODOM_POSE: usize = 1;
const SRC_ODOM_TWIST: usize = 2;
const SRC_IMU_RATE: usize = 3;
const SRC_IMU_ATT: usize = 4;
const SRC_GNSS: usize = 5;
const N_SRC: usize = 6;
/// Pose used for the progress "in view" test must be this close to the sweep (s).
const PROGRESS_POSE_TOLERANCE_S: f64 = 0.5;
/// Heading change below which the drive counts as straight for the progress hint (rad).
const STRAIGHT_HEADING_RAD: f64 = 0.35;
/// Rounds preceded by the sensor-level refinement (the last ones). Before the last but one, the
/// refinement only gives the per-view registration a better start and that round's solve
/// frees every error again: the refinement holds the reference sensor, and a reference still
/// carrying a common rotation error of a few tenths of a degree smears its own surface model
/// across headings, which the refinement then fits the other sensors to (2-sensor seed 28: 0.5
/// degree and 7 cm off after one refinement; the per-view solve after it was within 0.1 degree
/// and 1 cm, and a second refinement from there within the target).
const REFINE_ROUNDS: usize = 2;
/// Passes of (ground heights, sensor-level refinement) before each of those rounds.
const REFINE_PASSES: usize = 1;
/// A sensor whose ground near the target lies farther than this from the reference's after
/// calibration is reported (m): 2.5 times the 2 cm ground roughness + range noise of a road.
const GROUND_MISMATCH_M: f64 = 0.05;
/// A sensor whose ground plane near the target is tilted against the reference's by more than
/// this after calibration, and significantly ([`GROUND_TILT_SIGMAS`]), is reported (rad): the
/// issue's sensor-to-vehicle rotation tolerance. The planes of narrow strips seen from
/// different sides are poorly determined across the strip (several degrees on a strip a few
/// decimetres wide at 2 cm range noise), so the angle alone is not evidence.
const GROUND_TILT_MISMATCH_RAD: f64 = 0.3 * std::f64::consts::PI / 180.0;
/// Significance of a ground tilt (standard deviations of the 2-dof normal difference):
/// sqrt(13.8), the 99.9 % point of a chi-square with 2 degrees of freedom.
const GROUND_TILT_SIGMAS: f64 = 3.7;
/// A tilt above [`GROUND_TILT_MISMATCH_RAD`] but less significant than [`GROUND_TILT_SIGMAS`]
/// and above this (standard deviations) is suspect: the solve is run again from its result
/// (see [`Calibrator::solve_motion`]), with no flag. Measured on the U-turn seed sweeps (seeds
/// 10-30 and 1000-1011, 2 and 3 sensors): correct results showed tilts of at most 0.15 degree
/// and 1.05 sigma; 2-sensor seed 1006 showed 0.51 degree at 3.63 sigma and was 0.77 degree and
/// 15 cm off (a common roll error of the rig traded against the rear sensor's height).
const GROUND_TILT_SUSPECT_SIGMAS: f64 = 2.0;
/// The sensor-level refinement and the per-view registration disagreeing by more rotation than
/// this on a sensor's relative pose is reported (rad). On correct synthetic results they agree
/// to 0.05 degree on the rear sensor, while the per-view registration of the 10-view left
/// sensor sits 0.17-0.45 degree off (seeds 10-15; that bias of the per-view registration is why
/// the refinement sets the relative errors); wrong results seen disagree by 0.86 degree. The
/// disagreement always joins the covariance, so a quieter one is not a confident answer.
const CROSS_CHECK_MAX_ROTATION_RAD: f64 = 0.5 * std::f64::consts::PI / 180.0;
/// The same for translation (m): the per-view registration of the left sensor settles 2-5 cm
/// lower than the refinement on correct results (seeds 10-15), which this leaves quiet.
const CROSS_CHECK_MAX_TRANSLATION_M: f64 = 0.08;

/// Per sensor, the difference `[t (m), rotation vector (rad)]` between the relative pose of
/// `free` and that of `fixed` (reference frame; `None` for the reference and absent sensors).
fn cross_check_relative(fixed: &SolveOutput, free: &SolveOutput) -> Vec<Option<Vector6<f64>>> {
    let r = fixed.reference;
    (0..fixed.vehicle_from_lidar.len())
        .map(|s| {
            if s == r || free.reference != r || !fixed.active[s] || !free.active.get(s).copied().unwrap_or(false) {
                return None;
            }
            let a = fixed.vehicle_from_lidar[r].inverse() * fixed.vehicle_from_lidar[s];
            let b = free.vehicle_from_lidar[r].inverse() * free.vehicle_from_lidar[s];
            let w = (b.rotation * a.rotation.inverse()).scaled_axis();
            let t = b.translation.vector - a.translation.vector;
            Some(Vector6::new(t.x, t.y, t.z, w.x, w.y, w.z))
        })
        .collect()
}

/// A vehicle pose's covariance (`[x, y, z]` world, `[roll, pitch, yaw]`) in the chart of the
/// sensor-to-vehicle covariance (vehicle-frame `[t, rotation vector]`): the position block
/// turned into the vehicle frame. The Euler-angle block stands for the vehicle-frame rotation
/// vector, to first order for a vehicle near level.
fn vehicle_frame_pose_cov(world_from_vehicle: &Isometry3<f64>, cov: &Matrix6<f64>) -> Matrix6<f64> {
    let r = world_from_vehicle.rotation.to_rotation_matrix().into_inner().transpose();
    let mut j = Matrix6::<f64>::identity();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    let c = j * cov * j.transpose();
    if c.iter().all(|v| v.is_finite()) { (c + c.transpose()) * 0.5 } else { Matrix6::zeros() }
}

/// One motion-mode solve: its report, the warnings that flag it as not trustworthy (also in
/// the report) and the findings that make it suspect without a flag (not in the report).
#[derive(Debug, Clone)]
struct Pass {
    report: Report,
    flags: Vec<String>,
    suspicions: Vec<String>,
}

impl Pass {
    fn is_clean(&self) -> bool {
        self.flags.is_empty() && self.suspicions.is_empty()
    }
}

/// Largest accepted [`Config::max_restarts`].
const MAX_RESTARTS: usize = 5;

/// Upper limit of the coarse registration's initial standard deviation (m).
const MAX_COARSE_SIGMA_M: f64 = 1.0;

/// The calibrator: accumulates observations; `solve` runs filter, registration and solve.
#[derive(Debug, Clone)]
pub struct Calibrator {
    cfg: Config,
    sweeps: Vec<Sweep>,
    motion: Vec<Observation>,
    last_sweep_time: Vec<f64>,
    last_motion_time: [f64; 4],
    counts: InputCounts,
    yaw_unwrapped: Option<(f64, f64)>,
    yaw_range: (f64, f64),
    last_rate: Option<(f64, f64)>,
    last_pose: Option<(f64, Isometry3<f64>)>,
    in_view: Vec<usize>,
}

fn finite_cov(c: &[f64]) -> bool {
    c.iter().all(|v| v.is_finite())
}

impl Calibrator {
    /// Creates a calibrator; bad configuration is an error.
    pub fn new(cfg: Config) -> Result<Self, Error> {
        cfg.validate()?;
        let n = cfg.initial_vehicle_from_lidar.len();
        Ok(Self {
            cfg,
            sweeps: Vec::new(),
            motion: Vec::new(),
            last_sweep_time: vec![f64::NEG_INFINITY; n],
            last_motion_time: [f64::NEG_INFINITY; 4],
            counts: InputCounts { sweeps: vec![0; n], ..Default::default() },
            yaw_unwrapped: None,
            yaw_range: (0.0, 0.0),
            last_rate: None,
            last_pose: None,
            in_view: vec![0; n],
        })
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    fn track_yaw(&mut self, yaw: f64) {
        let u = match self.yaw_unwrapped {
            Some((raw, u)) => u + wrap_angle(yaw - raw),
            None => {
                self.yaw_range = (yaw, yaw);
                yaw
            }
        };
        self.yaw_unwrapped = Some((yaw, u));
        self.yaw_range = (self.yaw_range.0.min(u), self.yaw_range.1.max(u));
    }

    fn motion_stream(o: &Observation) -> usize {
        match o {
            Observation::Pose(_) => 0,
            Observation::Odometry(_) => 1,
            Observation::Imu(_) => 2,
            _ => 3,
        }
    }

    /// Adds one observation. Refusals are counted and returned; they never panic.
    pub fn push(&mut self, obs: Observation) -> Result<Accepted, Rejected> {
        let t = obs.time_s();
        if !t.is_finite() {
            self.counts.bad_values += 1;
            return Err(Rejected::NonFiniteTime);
        }
        match obs {
            Observation::Sweep(mut s) => {
                let n = self.cfg.initial_vehicle_from_lidar.len();
                if s.sensor >= n {
                    self.counts.unknown_sensor += 1;
                    return Err(Rejected::UnknownSensor { sensor: s.sensor, n_sensors: n });
                }
                if t <= self.last_sweep_time[s.sensor] {
                    self.counts.out_of_order += 1;
                    return Err(Rejected::OutOfOrder { time_s: t, last_s: self.last_sweep_time[s.sensor] });
                }
                if let Some(pt) = &s.point_time_s
                    && pt.len() != s.points.len()
                {
                    self.counts.bad_values += 1;
                    return Err(Rejected::PointTimeLength { got: pt.len(), expected: s.points.len() });
                }
                let before = s.points.len();
                if let Some(pt) = s.point_time_s.take() {
                    let (p, q): (Vec<_>, Vec<_>) = s
                        .points
                        .into_iter()
                        .zip(pt)
                        .filter(|(p, t)| p.iter().all(|v| v.is_finite()) && t.is_finite())
                        .unzip();
                    s.points = p;
                    s.point_time_s = Some(q);
                } else {
                    s.points.retain(|p| p.iter().all(|v| v.is_finite()));
                }
                let dropped = before - s.points.len();
                self.counts.non_finite_points += dropped;
                if s.points.is_empty() {
                    self.counts.empty_sweeps += 1;
                    return Err(Rejected::EmptySweep { sensor: s.sensor });
                }
                self.last_sweep_time[s.sensor] = t;
                self.counts.sweeps[s.sensor] += 1;
                if let (TargetRegion::Box(bx), Some((tp, pose))) = (&self.cfg.target, self.last_pose)
                    && (t - tp).abs() <= PROGRESS_POSE_TOLERANCE_S
                {
                    let tf = pose * self.cfg.initial_vehicle_from_lidar[s.sensor];
                    let inside =
                        s.points.iter().filter(|p| bx.contains(&tf.transform_point(&(**p).into()).coords)).count();
                    if inside >= self.cfg.extract.min_points {
                        self.in_view[s.sensor] += 1;
                    }
                }
                let acc = Accepted::Sweep { sensor: s.sensor, points: s.points.len(), dropped_non_finite: dropped };
                self.sweeps.push(s);
                Ok(acc)
            }
            other => {
                let stream = Self::motion_stream(&other);
                if t <= self.last_motion_time[stream] {
                    self.counts.out_of_order += 1;
                    return Err(Rejected::OutOfOrder { time_s: t, last_s: self.last_motion_time[stream] });
                }
                let valid = match &other {
                    Observation::Pose(p) => {
                        finite_cov(p.covariance.as_slice())
                            && p.world_from_vehicle.translation.vector.iter().all(|v| v.is_finite())
                            && p.world_from_vehicle.rotation.coords.iter().all(|v| v.is_finite())
                    }
                    Observation::Odometry(o) => {
                        o.forward_speed_m_s.is_finite()
                            && o.yaw_rate_rad_s.is_finite()
                            && finite_cov(o.twist_covariance.as_slice())
                            && o.pose.is_none_or(|(p, c)| {
                                finite_cov(c.as_slice()) && p.translation.vector.iter().all(|v| v.is_finite())
                            })
                    }
                    Observation::Imu(i) => {
                        i.yaw_rate_rad_s.is_finite()
                            && i.yaw_rate_std_rad_s > 0.0
                            && i.roll_pitch_rad.is_none_or(|(a, b)| a.is_finite() && b.is_finite())
                    }
                    Observation::Gnss(GnssMeasurement::Local { position_m, covariance, .. }) => {
                        position_m.iter().all(|v| v.is_finite()) && finite_cov(covariance.as_slice())
                    }
                    Observation::Gnss(GnssMeasurement::Geodetic {
                        latitude_deg,
                        longitude_deg,
                        altitude_m,
                        covariance_enu,
                        ..
                    }) => {
                        latitude_deg.is_finite()
                            && longitude_deg.is_finite()
                            && altitude_m.is_finite()
                            && finite_cov(covariance_enu.as_slice())
                    }
                    Observation::Sweep(_) => false,
                };
                if !valid {
                    self.counts.bad_values += 1;
                    return Err(Rejected::BadValue);
                }
                self.last_motion_time[stream] = t;
                match &other {
                    Observation::Pose(p) => {
                        self.track_yaw(p.world_from_vehicle.rotation.euler_angles().2);
                        self.last_pose = Some((t, p.world_from_vehicle));
                    }
                    Observation::Odometry(o) => {
                        if let Some((p, _)) = o.pose {
                            self.track_yaw(p.rotation.euler_angles().2);
                            self.last_pose = Some((t, p));
                        }
                    }
                    Observation::Imu(i) => {
                        // Integrated only while no pose gives the heading.
                        if self.last_pose.is_none() {
                            if let Some((t0, w0)) = self.last_rate {
                                let base = self.yaw_unwrapped.map_or(0.0, |(r, _)| r);
                                self.track_yaw(wrap_angle(base + 0.5 * (w0 + i.yaw_rate_rad_s) * (t - t0)));
                            } else {
                                self.track_yaw(0.0);
                            }
                        }
                        self.last_rate = Some((t, i.yaw_rate_rad_s));
                    }
                    _ => {}
                }
                self.counts.motion += 1;
                self.motion.push(other);
                Ok(Accepted::Motion)
            }
        }
    }

    /// Coverage, observability hints and the ready gate.
    pub fn progress(&self) -> Progress {
        let heading = self.yaw_range.1 - self.yaw_range.0;
        let mut reasons = Vec::new();
        let mut expected_unobservable = Vec::new();
        let n = self.cfg.initial_vehicle_from_lidar.len();
        let sweeps_in_view = match self.cfg.target {
            TargetRegion::Box(_) => Some(self.in_view.clone()),
            TargetRegion::Automatic { .. } => None,
        };
        match self.cfg.mode {
            Mode::Motion => {
                if self.motion.is_empty() {
                    reasons.push("no vehicle motion input yet (pose, odometry, GNSS or IMU)".to_string());
                }
                if heading < self.cfg.ready_min_heading_change_rad {
                    reasons.push(format!(
                        "drive a curve: yaw change so far {:.0} degrees, need {:.0}",
                        heading.to_degrees(),
                        self.cfg.ready_min_heading_change_rad.to_degrees()
                    ));
                }
                if heading < STRAIGHT_HEADING_RAD {
                    expected_unobservable.push("sensor-to-vehicle roll (about the direction of travel)".to_string());
                    expected_unobservable.push("sensor-to-vehicle translation x, y, z".to_string());
                } else {
                    expected_unobservable.push("sensor-to-vehicle translation z (planar motion)".to_string());
                }
                for s in 0..n {
                    let have = sweeps_in_view.as_ref().map_or(self.counts.sweeps[s], |v| v[s]);
                    if have < self.cfg.ready_min_sweeps_in_view {
                        reasons.push(format!(
                            "sensor {s}: {have} sweeps {} so far, need {}",
                            if sweeps_in_view.is_some() { "with the target in view" } else { "" },
                            self.cfg.ready_min_sweeps_in_view
                        ));
                    }
                }
            }
            Mode::StaticOverlap { .. } => {
                for s in 0..n {
                    if self.counts.sweeps[s] == 0 {
                        reasons.push(format!("sensor {s}: no sweep yet"));
                    }
                }
                expected_unobservable.push("sensor-to-vehicle (held at the reference sensor's prior)".to_string());
            }
        }
        Progress {
            heading_change_rad: heading,
            sweeps_per_sensor: self.counts.sweeps.clone(),
            sweeps_in_view,
            expected_unobservable,
            ready: reasons.is_empty(),
            reasons,
            counts: self.counts.clone(),
        }
    }

    /// Runs the calibration on everything pushed so far.
    pub fn solve(&self) -> Result<Report, Error> {
        match self.cfg.mode {
            Mode::Motion => self.solve_motion(),
            Mode::StaticOverlap { reference } => Ok(self.solve_static(reference)),
        }
    }

    fn solve_static(&self, reference: usize) -> Report {
        let n = self.cfg.initial_vehicle_from_lidar.len();
        let mut clouds = vec![Vec::new(); n];
        for s in &self.sweeps {
            clouds[s.sensor].extend_from_slice(&s.points);
        }
        let r = register_direct(&clouds, &self.cfg.initial_vehicle_from_lidar, reference, &self.cfg.direct);
        let mut warnings = Vec::new();
        for (s, c) in clouds.iter().enumerate() {
            if c.is_empty() {
                warnings.push(format!("sensor {s}: no points; extrinsic held at its initial value"));
            } else if self.cfg.direct.ground_align
                && s != reference
                && !r.ground_aligned.get(s).copied().unwrap_or(false)
            {
                warnings.push(format!(
                    "sensor {s}: no common ground plane with sensor {reference}; started from the initial guess"
                ));
            }
        }
        let tref = r.vehicle_from_lidar[reference];
        let reference_from_lidar = r.vehicle_from_lidar.iter().map(|t| tref.inverse() * t).collect();
        let prior = self.prior_cov();
        let covariance =
            r.covariance.iter().enumerate().map(|(s, c)| if s == reference { prior } else { c + prior }).collect();
        Report {
            estimate: Estimate {
                vehicle_from_lidar: r.vehicle_from_lidar.clone(),
                reference,
                reference_from_lidar,
                covariance,
                relative_covariance: r.covariance.clone(),
                observability: Observability {
                    sensor_to_vehicle: [false; 6],
                    sensor_to_sensor: vec![[true; 6]; n],
                    held_at_prior: vec![format!(
                        "sensor-to-vehicle of the whole rig: held at sensor {reference}'s initial value"
                    )],
                },
            },
            residuals: Residuals { direct_before: r.before, direct_after: r.after, ..Default::default() },
            usage: Usage {
                views_per_sensor: clouds.iter().map(|c| usize::from(!c.is_empty())).collect(),
                input: self.counts.clone(),
                ..Default::default()
            },
            termination: Termination::Converged,
            target_box: None,
            warnings,
            target_points_initial: Vec::new(),
            target_points_final: Vec::new(),
        }
    }

    fn prior_cov(&self) -> Matrix6<f64> {
        let (t, r) = (self.cfg.prior_translation_std_m.powi(2), self.cfg.prior_rotation_std_rad.powi(2));
        Matrix6::from_diagonal(&nalgebra::Vector6::new(t, t, t, r, r, r))
    }

    /// Filter measurements and the initial state from the motion observations.
    fn motion_measurements(&self) -> Result<(InitialState, Vec<Measurement>), Error> {
        let mut obs: Vec<&Observation> = self.motion.iter().collect();
        obs.sort_by(|a, b| a.time_s().total_cmp(&b.time_s()));
        let origin = self.cfg.gnss_origin.or_else(|| {
            obs.iter().find_map(|o| match o {
                Observation::Gnss(GnssMeasurement::Geodetic { latitude_deg, longitude_deg, altitude_m, .. }) => {
                    Some((*latitude_deg, *longitude_deg, *altitude_m))
                }
                _ => None,
            })
        });
        let mut meas = Vec::new();
        let pose_rows = vec![ukf::PX, ukf::PY, ukf::PZ, ukf::PHI, ukf::THETA, ukf::PSI];
        let pose_meas = |t: f64, p: &Isometry3<f64>, c: &Matrix6<f64>, src: usize| {
            let (r, pi, y) = p.rotation.euler_angles();
            let tr = p.translation.vector;
            Measurement {
                time_s: t,
                rows: pose_rows.clone(),
                z: DVector::from_vec(vec![tr.x, tr.y, tr.z, r, pi, y]),
                r: DMatrix::from_fn(6, 6, |i, j| c[(i, j)]),
                source: src,
            }
        };
        for o in &obs {
            match o {
                Observation::Pose(p) => meas.push(pose_meas(p.time_s, &p.world_from_vehicle, &p.covariance, SRC_POSE)),
                Observation::Odometry(od) => {
                    if let Some((p, c)) = &od.pose {
                        meas.push(pose_meas(od.time_s, p, c, SRC_ODOM_POSE));
                    }
                    meas.push(Measurement {
                        time_s: od.time_s,
                        rows: vec![ukf::V, ukf::W],
                        z: DVector::from_vec(vec![od.forward_speed_m_s, od.yaw_rate_rad_s]),
                        r: DMatrix::from_fn(2, 2, |i, j| od.twist_covariance[(i, j)]),
                        source: SRC_ODOM_TWIST,
                    });
                }
                Observation::Imu(i) => {
                    meas.push(Measurement {
                        time_s: i.time_s,
                        rows: vec![ukf::W],
                        z: DVector::from_vec(vec![i.yaw_rate_rad_s]),
                        r: DMatrix::from_element(1, 1, i.yaw_rate_std_rad_s.powi(2)),
                        source: SRC_IMU_RATE,
                    });
                    if let Some((r, p)) = i.roll_pitch_rad {
                        let v = i.attitude_std_rad.powi(2);
                        meas.push(Measurement {
                            time_s: i.time_s,
                            rows: vec![ukf::PHI, ukf::THETA],
                            z: DVector::from_vec(vec![r, p]),
                            r: DMatrix::from_diagonal(&DVector::from_vec(vec![v, v])),
                            source: SRC_IMU_ATT,
                        });
                    }
                }
                Observation::Gnss(g) => {
                    let (t, pos, c) = match g {
                        GnssMeasurement::Local { time_s, position_m, covariance } => {
                            (*time_s, *position_m, *covariance)
                        }
                        GnssMeasurement::Geodetic {
                            time_s,
                            latitude_deg,
                            longitude_deg,
                            altitude_m,
                            covariance_enu,
                        } => (
                            *time_s,
                            ukf::geodetic_to_enu(
                                *latitude_deg,
                                *longitude_deg,
                                *altitude_m,
                                origin.unwrap_or((0.0, 0.0, 0.0)),
                            ),
                            *covariance_enu,
                        ),
                    };
                    meas.push(Measurement {
                        time_s: t,
                        rows: vec![ukf::PX, ukf::PY, ukf::PZ],
                        z: DVector::from_vec(vec![pos.x, pos.y, pos.z]),
                        r: DMatrix::from_fn(3, 3, |i, j| c[(i, j)]),
                        source: SRC_GNSS,
                    });
                }
                Observation::Sweep(_) => {}
            }
        }
        let positional = meas.iter().filter(|m| m.rows.contains(&ukf::PX)).count();
        if positional < 2 {
            return Err(Error::TooFewMotionMeasurements { min: 2, got: positional });
        }
        // Initial state: the first full pose, else the first two position fixes.
        let mut x = State::zeros();
        let mut p = StateCov::from_diagonal(&nalgebra::SVector::<f64, 8>::from_column_slice(&[
            1.0, 1.0, 0.25, 4.0, 0.25, 1.0, 0.01, 0.01,
        ]));
        let t0 = meas[0].time_s;
        if let Some(m) = meas.iter().find(|m| m.rows.len() == 6) {
            for (k, &r) in m.rows.iter().enumerate() {
                x[r] = m.z[k];
                p[(r, r)] = m.r[(k, k)].max(1e-6) * 4.0;
            }
        } else {
            let pos: Vec<&Measurement> = meas.iter().filter(|m| m.rows.len() == 3).collect();
            let a = &pos[0];
            let b = pos
                .iter()
                .find(|m| ((m.z[0] - a.z[0]).powi(2) + (m.z[1] - a.z[1]).powi(2)).sqrt() > 1.0)
                .unwrap_or(&pos[pos.len() - 1]);
            x[ukf::PX] = a.z[0];
            x[ukf::PY] = a.z[1];
            x[ukf::PZ] = a.z[2];
            x[ukf::PSI] = (b.z[1] - a.z[1]).atan2(b.z[0] - a.z[0]);
        }
        if let Some(m) = meas.iter().find(|m| m.rows.contains(&ukf::V)) {
            x[ukf::V] = m.z[0];
            x[ukf::W] = m.z[1];
        }
        Ok((InitialState { mean: x, cov: p, time_s: t0 }, meas))
    }

    /// The motion-mode solve: one pass from the initial extrinsics and, while a pass's own
    /// checks flag it or find it suspect, passes from the previous pass's result
    /// ([`Config::max_restarts`]).
    ///
    /// Why: the coarse rounds can leave the whole rig with a common rotation error of the order
    /// of a degree that the later rounds, each a correction of the previous one, do not remove;
    /// the checks see it (a ground tilt between sensors that see the target from different
    /// headings, the two relative solves disagreeing). Started from that result, the coarse
    /// rounds begin within a degree and usually converge: of the flagged seeds of
    /// `examples/seed_sweep.rs`, 3-sensor seeds 13, 20 and 28 then meet the target (13 went
    /// from 0.76 to 0.06 degree sensor-to-sensor) and 2-sensor seed 23 from 1.07 to 0.29 degree,
    /// but 3-sensor seed 23 passes the checks 1.6 degrees off. So the first pass's flags stay in
    /// the report (prefixed "first solve: "), and the change between the first and the last
    /// pass, which says how far the answer depends on the start, joins the covariance (in both
    /// charts). A suspect first pass (2-sensor seed 1006: a 0.51 degree tilt at 3.6 sigma, 0.77
    /// degree and 15 cm off with no flag) is restarted the same way (then 0.13 degree, 3.0 cm,
    /// within its covariance) and its suspicion reported without a flag.
    fn solve_motion(&self) -> Result<Report, Error> {
        let first = self.solve_motion_pass(&self.cfg.initial_vehicle_from_lidar)?;
        if first.is_clean() || self.cfg.max_restarts == 0 {
            let mut report = first.report;
            report.warnings.extend(first.suspicions);
            return Ok(report);
        }
        let mut last = first.clone();
        let mut restarts = 0;
        while !last.is_clean() && restarts < self.cfg.max_restarts {
            last = self.solve_motion_pass(&last.report.estimate.vehicle_from_lidar)?;
            restarts += 1;
        }
        let still = !last.is_clean();
        let mut report = last.report;
        let (a, b) = (&first.report.estimate, &report.estimate.clone());
        let (ra, rb) = (a.reference, b.reference);
        let mut worst = (0f64, 0f64);
        for s in 0..a.vehicle_from_lidar.len() {
            let d = vec_from_iso(&(b.vehicle_from_lidar[s] * a.vehicle_from_lidar[s].inverse()));
            report.estimate.covariance[s] += d * d.transpose();
            worst.0 = worst.0.max(d.fixed_rows::<3>(3).norm());
            if s != rb && ra == rb {
                let rel = |e: &Estimate| e.vehicle_from_lidar[rb].inverse() * e.vehicle_from_lidar[s];
                let dr = vec_from_iso(&(rel(b) * rel(a).inverse()));
                report.estimate.relative_covariance[s] += dr * dr.transpose();
                worst = (worst.0.max(dr.fixed_rows::<3>(3).norm()), worst.1.max(dr.fixed_rows::<3>(0).norm()));
            }
        }
        // The first solve's flags stay: a restart whose checks pass is closer to the truth on
        // most flagged seeds, but not on all (3-sensor seed 23 passes them 1.6 degrees off).
        // Its suspicions are reported as such.
        report.warnings.extend(first.flags.iter().chain(&first.suspicions).map(|w| format!("first solve: {w}")));
        report.warnings.extend(last.suspicions);
        report.warnings.push(format!(
            "the first solve's own checks {} it; it was run again from its result {restarts} time(s){}; the rotations moved by up to {:.2} degrees and the sensor-to-sensor translations by up to {:.1} cm, which joins the covariance (a new calibration started from this result would confirm it)",
            if first.flags.is_empty() { "found it suspect" } else { "flagged" },
            if still { " and it is still suspect or flagged" } else { ", whose checks pass" },
            worst.0.to_degrees(),
            100.0 * worst.1
        ));
        Ok(report)
    }

    /// One motion-mode pass from `start` (the extrinsics the registration rounds begin with).
    fn solve_motion_pass(&self, start: &[Isometry3<f64>]) -> Result<Pass, Error> {
        let n = self.cfg.initial_vehicle_from_lidar.len();
        let (init, meas) = self.motion_measurements()?;
        let traj = ukf::filter_and_smooth(&init, &meas, N_SRC, &self.cfg.ukf)?;
        let mut usage = Usage {
            views_per_sensor: vec![0; n],
            no_pose: vec![0; n],
            pose_too_uncertain: vec![0; n],
            target_not_in_view: vec![0; n],
            target_rejected: vec![0; n],
            motion_gated: traj.gated_per_source.iter().sum(),
            motion_used: traj.used_per_source.iter().sum(),
            longest_pose_gap_s: traj.longest_gap_s,
            input: self.counts.clone(),
            ..Default::default()
        };
        let mut warnings = Vec::new();
        if usage.motion_gated > 0 {
            warnings.push(format!(
                "{} motion measurements rejected by the innovation gate (jumps in a pose source?)",
                usage.motion_gated
            ));
        }
        if traj.longest_gap_s > self.cfg.max_pose_gap_s {
            warnings.push(format!(
                "motion input stopped for {:.2} s (limit {:.2} s); sweeps in the gap were not used",
                traj.longest_gap_s, self.cfg.max_pose_gap_s
            ));
        }
        // World clouds with the initial extrinsics.
        struct Posed {
            sensor: usize,
            pose: Isometry3<f64>,
            world: Vec<Vector3<f64>>,
        }
        let mut posed: Vec<Posed> = Vec::new();
        // Per sensor, the sum of its sweeps' pose covariances in the vehicle frame (see
        // `vehicle_frame_pose_cov`) and their count.
        let mut pose_cov_sum = vec![(Matrix6::<f64>::zeros(), 0usize); n];
        for s in &self.sweeps {
            let Some(pc) = traj.pose_at(s.time_s, self.cfg.max_pose_gap_s) else {
                usage.no_pose[s.sensor] += 1;
                continue;
            };
            let pstd = (pc.covariance[(0, 0)].max(pc.covariance[(1, 1)])).max(0.0).sqrt();
            if pstd > self.cfg.max_pose_std_m {
                usage.pose_too_uncertain[s.sensor] += 1;
                continue;
            }
            let ext = self.cfg.initial_vehicle_from_lidar[s.sensor];
            let world: Vec<Vector3<f64>> = match &s.point_time_s {
                Some(pt) => s
                    .points
                    .iter()
                    .zip(pt)
                    .map(|(p, &t)| {
                        let pose = traj
                            .pose_at(t, self.cfg.max_pose_gap_s)
                            .map_or(pc.world_from_vehicle, |q| q.world_from_vehicle);
                        (pose * ext).transform_point(&(*p).into()).coords
                    })
                    .collect(),
                None => {
                    let tf = pc.world_from_vehicle * ext;
                    s.points.iter().map(|p| tf.transform_point(&(*p).into()).coords).collect()
                }
            };
            let acc = &mut pose_cov_sum[s.sensor];
            acc.0 += vehicle_frame_pose_cov(&pc.world_from_vehicle, &pc.covariance);
            acc.1 += 1;
            posed.push(Posed { sensor: s.sensor, pose: pc.world_from_vehicle, world });
        }
        let mut rng = ChaCha8Rng::seed_from_u64(self.cfg.seed);
        let bx = match &self.cfg.target {
            TargetRegion::Box(b) => *b,
            TargetRegion::Automatic { max_extent_m, margin_m } => {
                let clouds: Vec<Vec<Vector3<f64>>> = posed.iter().map(|p| p.world.clone()).collect();
                auto_target_box(&clouds, &self.cfg.extract, *max_extent_m, *margin_m, &mut rng)
                    .ok_or(Error::TooFewTargetSweeps { min: 1, got: 0 })?
            }
        };
        // Expected misregistration from the priors, at the target.
        let centre = (bx.min + bx.max) / 2.0;
        let lever = crate::mathx::median(
            &posed.iter().map(|p| (p.pose.translation.vector - centre).norm()).collect::<Vec<_>>(),
        );
        let expected_m = self.cfg.prior_rotation_std_rad * lever + self.cfg.prior_translation_std_m;
        let mut current = start.to_vec();
        // Indices into `warnings` of the messages that flag the result as not trustworthy.
        let mut flags: Vec<usize> = Vec::new();
        // Findings that call for a restart but flag nothing.
        let mut suspicions: Vec<String> = Vec::new();
        let min_views = self.cfg.min_target_sweeps_per_sensor;
        let mut last = None;
        let mut final_ground_offsets = vec![None; n];
        let mut final_ground_tilts = vec![None; n];
        let mut cross_check: Vec<Option<Vector6<f64>>> = vec![None; n];
        let mut cross_check_common: Option<Vector6<f64>> = None;
        // Covariance of the sensor-level refinement's relative corrections (vehicle frame).
        let mut refine_cov: Vec<Option<Matrix6<f64>>> = vec![None; n];
        for (round, rc) in self.cfg.registration_rounds.iter().enumerate() {
            let mut reg_cfg = rc.clone();
            if round == 0 {
                reg_cfg.sigma0_m = reg_cfg.sigma0_m.max(expected_m.min(MAX_COARSE_SIGMA_M));
            }
            let is_last = round + 1 == self.cfg.registration_rounds.len();
            let refine_now = round + REFINE_ROUNDS >= self.cfg.registration_rounds.len()
                && round > 0
                && self.cfg.relative_refine_iterations > 0;
            if refine_now {
                let mut sv = Vec::new();
                let mut seen = vec![0usize; n];
                for p in &posed {
                    let corr = current[p.sensor] * self.cfg.initial_vehicle_from_lidar[p.sensor].inverse();
                    let tf = p.pose * corr * p.pose.inverse();
                    let world: Vec<Vector3<f64>> =
                        p.world.iter().map(|q| tf.transform_point(&(*q).into()).coords).collect();
                    if let Ok((pts, ground)) = extract_target_and_ground(&world, &bx, &self.cfg.extract, &mut rng) {
                        seen[p.sensor] += 1;
                        sv.push(SensorView {
                            sensor: p.sensor,
                            world_from_vehicle: p.pose,
                            world_pts: thin(&pts, self.cfg.max_points_per_sweep),
                            ground_pts: thin(&ground, self.cfg.max_points_per_sweep),
                        });
                    }
                }
                clean_ground_views(&mut sv, n);
                let reference = seen.iter().position(|&c| c >= min_views).unwrap_or(0);
                // Heights: every sensor's ground near the target onto the reference's (a flat
                // patch of ground). The target's vertical faces leave a sensor's height free and
                // its grazing top faces fix it weakly; the registration can settle decimetres off.
                // Alternated with the refinement, which then starts from matching ground.
                let move_sensor = |sv: &mut Vec<SensorView>, s: usize, k: &Isometry3<f64>| {
                    for v in sv.iter_mut().filter(|v| v.sensor == s) {
                        let t = v.world_from_vehicle * k * v.world_from_vehicle.inverse();
                        for q in v.world_pts.iter_mut().chain(v.ground_pts.iter_mut()) {
                            *q = t.transform_point(&(*q).into()).coords;
                        }
                    }
                };
                for pass in 0..=REFINE_PASSES {
                    let offs = ground_offsets(&sv, n, reference);
                    for (s, off) in offs.into_iter().enumerate() {
                        if s != reference
                            && let Some((h, _)) = off
                        {
                            let dz = Isometry3::translation(0.0, 0.0, -h);
                            current[s] = dz * current[s];
                            move_sensor(&mut sv, s, &dz);
                        }
                    }
                    if pass == REFINE_PASSES {
                        break;
                    }
                    let (corr, covs) =
                        refine_relative(&sv, n, reference, &reg_cfg, self.cfg.relative_refine_iterations);
                    refine_cov = covs;
                    for (s, k) in corr.iter().enumerate() {
                        current[s] = k * current[s];
                        move_sensor(&mut sv, s, k);
                    }
                }
            }
            let mut u = usage.clone();
            let mut per_sensor: Vec<Vec<PosedTarget>> = vec![Vec::new(); n];
            for p in &posed {
                // World points with the current extrinsic estimate.
                let corr = current[p.sensor] * self.cfg.initial_vehicle_from_lidar[p.sensor].inverse();
                let tf = p.pose * corr * p.pose.inverse();
                let world: Vec<Vector3<f64>> =
                    p.world.iter().map(|q| tf.transform_point(&(*q).into()).coords).collect();
                match extract_target_and_ground(&world, &bx, &self.cfg.extract, &mut rng) {
                    Ok((pts, ground)) => per_sensor[p.sensor].push((p.pose, pts, ground)),
                    Err(ExtractFailure::NotInView) => u.target_not_in_view[p.sensor] += 1,
                    Err(_) => u.target_rejected[p.sensor] += 1,
                }
            }
            clean_ground(&mut per_sensor);
            let mut views: Vec<Vec<Vector3<f64>>> = Vec::new();
            let mut meta: Vec<(usize, Isometry3<f64>)> = Vec::new();
            for (s, v) in per_sensor.iter().enumerate() {
                if v.len() < min_views {
                    continue;
                }
                let k = v.len().min(self.cfg.max_sweeps_per_sensor);
                for i in 0..k {
                    let idx = if k > 1 { i * (v.len() - 1) / (k - 1) } else { 0 };
                    let (pose, pts, ground) = &v[idx];
                    // The ground near the target joins the view: where sensors see the same patch
                    // it ties their heights and tilts together.
                    let mut all = pts.clone();
                    all.extend_from_slice(ground);
                    views.push(thin(&all, self.cfg.max_points_per_sweep));
                    meta.push((s, *pose));
                }
            }
            let active = per_sensor.iter().filter(|v| v.len() >= min_views).count();
            if active < 2 {
                return Err(Error::TooFewTargetSweeps { min: min_views, got: active });
            }
            let reg = register(&views, None, &reg_cfg)?;
            let rms: Vec<f64> = reg.view_rms_m.iter().copied().filter(|v| v.is_finite()).collect();
            let med = crate::mathx::median(&rms);
            let mut inputs = Vec::new();
            for (j, (s, pose)) in meta.iter().enumerate() {
                let r = reg.view_rms_m[j];
                if !rms.is_empty() && (!r.is_finite() || r > self.cfg.max_registration_rms_factor * med.max(1e-4)) {
                    u.registration_outliers += 1;
                    continue;
                }
                u.views_per_sensor[*s] += 1;
                // The view's world cloud was built with `current`; express the registration
                // against the pose so the solve returns a correction of `current`.
                inputs.push(ViewInput {
                    sensor: *s,
                    world_from_vehicle: *pose,
                    model_from_world: reg.model_from_world[j],
                });
            }
            let corners = obb_corners(&reg.centres);
            let prior_std = (self.cfg.prior_translation_std_m, self.cfg.prior_rotation_std_rad);
            let mut solve_cfg = self.cfg.solve.clone();
            if refine_now && is_last {
                // The relative errors come from the sensor-level refinement; this solve only
                // adds the common (sensor-to-vehicle) error.
                solve_cfg.solve_relative = false;
            }
            let out = solve_two_stage(&inputs, &current, &corners, prior_std, &solve_cfg)?;
            if refine_now && is_last {
                // Cross-check of the sensor-level refinement (which set the sensor-to-sensor
                // errors of this round) against the per-view registration of this round: the
                // two-stage solve with the relative errors free. Both see the same data through
                // different models (one rigid motion per sensor against the other sensors'
                // surfaces, versus one motion per view against all views); where they disagree
                // the data do not pin the relative pose down as tightly as either covariance
                // says (seen: a left sensor with 10 views trading height against pitch, a
                // reference with a large common roll error smearing its own surface model).
                // The disagreement joins the covariance, and a large one is reported.
                let free = solve_two_stage(&inputs, &current, &corners, prior_std, &self.cfg.solve)?;
                cross_check = cross_check_relative(&out, &free);
                cross_check_common = (free.reference == out.reference).then(|| {
                    let r = out.reference;
                    vec_from_iso(&(free.vehicle_from_lidar[r] * out.vehicle_from_lidar[r].inverse()))
                });
            }
            let mut pts_initial = Vec::new();
            let mut pts_final = Vec::new();
            if is_last {
                for (s, v) in per_sensor.iter().enumerate() {
                    // The sweeps were put in the world with `current`; move them to the initial
                    // and to the final extrinsic.
                    let to_init = self.cfg.initial_vehicle_from_lidar[s] * current[s].inverse();
                    let to_final = out.vehicle_from_lidar[s] * current[s].inverse();
                    for (pose, pts, _) in v {
                        let a = pose * to_init * pose.inverse();
                        let b = pose * to_final * pose.inverse();
                        let stride = pts.len().div_ceil(TARGET_POINTS_PER_VIEW).max(1);
                        for q in pts.iter().step_by(stride) {
                            pts_initial.push((s, a.transform_point(&(*q).into()).coords));
                            pts_final.push((s, b.transform_point(&(*q).into()).coords));
                        }
                    }
                }
            }
            if is_last {
                let sv: Vec<SensorView> = per_sensor
                    .iter()
                    .enumerate()
                    .flat_map(|(s, v)| {
                        let to_final = out.vehicle_from_lidar[s] * current[s].inverse();
                        v.iter().map(move |(pose, _, ground)| {
                            let b = pose * to_final * pose.inverse();
                            SensorView {
                                sensor: s,
                                world_from_vehicle: *pose,
                                world_pts: Vec::new(),
                                ground_pts: ground.iter().map(|q| b.transform_point(&(*q).into()).coords).collect(),
                            }
                        })
                    })
                    .collect();
                final_ground_offsets = ground_offsets(&sv, n, out.reference);
                final_ground_tilts = ground_tilts(&sv, n, out.reference);
            }
            current = out.vehicle_from_lidar.clone();
            last = Some((out, u, med, per_sensor.iter().map(Vec::len).collect::<Vec<_>>(), pts_initial, pts_final));
        }
        let Some((out, u, med, usable, target_points_initial, target_points_final)) = last else {
            return Err(Error::TooFewTargetSweeps { min: min_views, got: 0 });
        };
        usage = u;
        let mut out = out;
        for (s, h) in final_ground_offsets.iter().enumerate() {
            if let Some((h, _)) = h
                && h.abs() > GROUND_MISMATCH_M
                && s != out.reference
                && out.active.get(s).copied().unwrap_or(false)
            {
                // Not a confident answer: the height gets the prior's variance.
                let pz = self.cfg.prior_translation_std_m.powi(2);
                out.relative_covariance[s][(2, 2)] = out.relative_covariance[s][(2, 2)].max(2.0 * pz);
                out.covariance[s][(2, 2)] = out.covariance[s][(2, 2)].max(pz);
                flags.push(warnings.len());
                warnings.push(format!(
                    "sensor {s}: its ground near the target lies {:.1} cm {} sensor {}'s after calibration; its height and tilt relative to that sensor are not trustworthy (uneven ground, or views that share no surface)",
                    100.0 * h.abs(),
                    if *h > 0.0 { "above" } else { "below" },
                    out.reference
                ));
            }
        }
        for (s, a) in final_ground_tilts.iter().enumerate() {
            if let Some(t) = a
                && t.angle_rad > GROUND_TILT_MISMATCH_RAD
                && (GROUND_TILT_SUSPECT_SIGMAS..=GROUND_TILT_SIGMAS).contains(&t.sigmas)
                && s != out.reference
                && out.active.get(s).copied().unwrap_or(false)
            {
                suspicions.push(format!(
                    "sensor {s}: its ground near the target is tilted {:.2} degrees ({:.1} sigma) against sensor {}'s after calibration",
                    t.angle_rad.to_degrees(),
                    t.sigmas,
                    out.reference
                ));
            }
            if let Some(t) = a
                && t.angle_rad > GROUND_TILT_MISMATCH_RAD
                && t.sigmas > GROUND_TILT_SIGMAS
                && s != out.reference
                && out.active.get(s).copied().unwrap_or(false)
            {
                let pr = self.cfg.prior_rotation_std_rad.powi(2);
                for k in 3..5 {
                    out.relative_covariance[s][(k, k)] = out.relative_covariance[s][(k, k)].max(2.0 * pr);
                }
                // Sensors that see the target at different headings see a COMMON roll / pitch
                // error as a ground tilt between them (twice the error for opposite headings:
                // seen on 3-sensor seeds 13, 23, 28 with the rig's roll 0.7-1.7 degrees off and
                // a 1.3-1.7 degree tilt), so every sensor's roll and pitch get the prior.
                for (c, &act) in out.covariance.iter_mut().zip(&out.active) {
                    if act {
                        for k in 3..5 {
                            c[(k, k)] = c[(k, k)].max(pr);
                        }
                    }
                }
                flags.push(warnings.len());
                warnings.push(format!(
                    "sensor {s}: its ground near the target is tilted {:.2} degrees ({:.1} sigma) against sensor {}'s after calibration; its roll and pitch relative to that sensor, and the roll and pitch of every sensor to the vehicle, are not trustworthy (uneven ground, or views that share no surface)",
                    t.angle_rad.to_degrees(),
                    t.sigmas,
                    out.reference
                ));
            }
        }
        // The relative poses come from the refinement: its (cluster-robust) covariance joins
        // both covariances, the relative one turned into the reference frame.
        let tr_inv = out.vehicle_from_lidar[out.reference].inverse();
        // To first order `iso_from_vec` is the SE(3) exponential in the same `[rho; phi]`
        // order, so the left perturbation transforms with the SE(3) adjoint.
        let ad = calib_core::se3::adjoint(&tr_inv);
        for (s, c) in refine_cov.iter().enumerate() {
            let Some(c) = c else { continue };
            if s == out.reference || !out.active.get(s).copied().unwrap_or(false) {
                continue;
            }
            out.covariance[s] += c;
            out.relative_covariance[s] += ad * c * ad.transpose();
        }
        // The two solves' common (sensor-to-vehicle) errors differ too: the difference of the
        // reference's extrinsic joins every sensor's covariance (2-sensor seeds reported the
        // reference's rotation to 0.01 degree while 0.05-0.1 degree off; the solves differed by
        // about that).
        if let Some(mut d) = cross_check_common {
            // Axes held at their prior keep exactly the prior's variance.
            for (a, ok) in out.common_observable.iter().enumerate() {
                if !ok {
                    d[a] = 0.0;
                }
            }
            let extra = d * d.transpose();
            for (c, &act) in out.covariance.iter_mut().zip(&out.active) {
                if act {
                    *c += extra;
                }
            }
        }
        // The extrinsics are relative to the poses the views are referred to. An error of the
        // vehicle's pose shared by a sensor's views (a heading the smoother holds a few
        // hundredths of a degree off through the drive, a position off along the track) moves
        // that sensor's extrinsic by exactly that error, unseen by the registration. Each
        // sensor's mean pose covariance over its sweeps (as if fully correlated) joins its
        // covariance to the vehicle; the sensors see the target at different times (the front
        // one before the rear one), so the pose errors of their views differ, and the sum of
        // the sensor's and the reference's joins the relative covariance. Seen before: 2-sensor
        // seeds reported the reference's yaw to the vehicle to 0.01 degree, 4-5 sigma below its
        // error, while the smoothed heading was known to 0.028 degree; the rear sensor's
        // relative position along the track was 1.1-1.4 cm off at 0.4 cm.
        let mean_pose_cov: Vec<Matrix6<f64>> =
            pose_cov_sum.iter().map(|(c, k)| if *k > 0 { c / *k as f64 } else { Matrix6::zeros() }).collect();
        for s in 0..n {
            if !out.active.get(s).copied().unwrap_or(false) {
                continue;
            }
            // Axes held at their prior keep exactly the prior's variance.
            let mut c = mean_pose_cov[s];
            for (a, ok) in out.common_observable.iter().enumerate() {
                if !ok {
                    c.row_mut(a).fill(0.0);
                    c.column_mut(a).fill(0.0);
                }
            }
            out.covariance[s] += c;
            if s != out.reference {
                out.relative_covariance[s] += ad * (mean_pose_cov[s] + mean_pose_cov[out.reference]) * ad.transpose();
            }
        }
        for (s, d) in cross_check.iter().enumerate() {
            let Some(d) = d else { continue };
            if !out.active.get(s).copied().unwrap_or(false) || s == out.reference {
                continue;
            }
            let extra = d * d.transpose();
            out.relative_covariance[s] += extra;
            out.covariance[s] += extra;
            let rot = d.fixed_rows::<3>(3).norm();
            let tr = d.fixed_rows::<3>(0).norm();
            if rot > CROSS_CHECK_MAX_ROTATION_RAD || tr > CROSS_CHECK_MAX_TRANSLATION_M {
                flags.push(warnings.len());
                warnings.push(format!(
                    "sensor {s}: the sensor-level refinement and the per-view registration disagree by {:.2} degrees and {:.1} cm on its pose relative to sensor {}; the result is not trustworthy to better than that (too few views of it, or views that share little surface with the other sensors)",
                    rot.to_degrees(),
                    100.0 * tr,
                    out.reference
                ));
            }
        }
        for (s, &c) in usable.iter().enumerate() {
            if c < min_views {
                warnings.push(format!(
                    "sensor {s} sees the target in only {c} usable sweeps (need {min_views}); its extrinsic is held at the initial value"
                ));
            }
        }
        let mut held = Vec::new();
        for (a, ok) in out.common_observable.iter().enumerate() {
            if !ok {
                held.push(format!(
                    "sensor-to-vehicle {}: not determined by this drive; held at the initial value",
                    AXIS_NAMES[a]
                ));
            }
        }
        for s in 0..n {
            if !out.active[s] {
                held.push(format!("sensor {s}: never saw the target; held at the initial value"));
                continue;
            }
            for (a, ok) in out.relative_observable[s].iter().enumerate() {
                if !ok {
                    held.push(format!(
                        "sensor {s} relative to sensor {} {}: not determined; held at the initial value",
                        out.reference, AXIS_NAMES[a]
                    ));
                }
            }
        }
        if !out.common_observable[3..].iter().all(|&b| b) {
            warnings.push(
                "drive a curve (>= 90 degrees of heading change) to determine all sensor-to-vehicle rotations"
                    .to_string(),
            );
        }
        // An undetermined common translation axis is held where the user expects it: the
        // reference sensor keeps its initial coordinate on that axis (the solve's rotation
        // corrections act about the vehicle origin and would move it), and every active sensor
        // shifts with it, which keeps the sensor-to-sensor transforms.
        let mut vehicle_from_lidar = out.vehicle_from_lidar.clone();
        let r = out.reference;
        let delta =
            self.cfg.initial_vehicle_from_lidar[r].translation.vector - vehicle_from_lidar[r].translation.vector;
        for a in (0..3).filter(|&a| !out.common_observable[a]) {
            for (s, t) in vehicle_from_lidar.iter_mut().enumerate() {
                if out.active.get(s).copied().unwrap_or(false) {
                    t.translation.vector[a] += delta[a];
                }
            }
        }
        let tref = vehicle_from_lidar[r];
        let reference_from_lidar = vehicle_from_lidar.iter().map(|t| tref.inverse() * t).collect();
        let flags = flags.iter().map(|&i| warnings[i].clone()).collect();
        let report = Report {
            estimate: Estimate {
                vehicle_from_lidar,
                reference: out.reference,
                reference_from_lidar,
                covariance: out.covariance.clone(),
                relative_covariance: out.relative_covariance.clone(),
                observability: Observability {
                    sensor_to_vehicle: out.common_observable,
                    sensor_to_sensor: out.relative_observable.clone(),
                    held_at_prior: held,
                },
            },
            residuals: Residuals {
                pair_rms_initial_m: out.rms_initial_m,
                pair_rms_final_m: out.rms_final_m,
                registration_rms_m: med,
                ..Default::default()
            },
            usage,
            termination: if out.converged { Termination::Converged } else { Termination::IterationLimit },
            target_box: Some(bx),
            warnings,
            target_points_initial,
            target_points_final,
        };
        Ok(Pass { report, flags, suspicions })
    }
}
