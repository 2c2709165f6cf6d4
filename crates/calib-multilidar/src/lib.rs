//! Multi-LiDAR extrinsic calibration (CaLiV-style, spec `multilidar.md` part B): a vehicle
//! drives past a static target; every sweep of every LiDAR is put in the world with the vehicle
//! pose and the initial extrinsic, all target sweeps are registered jointly to one Gaussian
//! mixture, and the registration corrections are explained by one extrinsic error per sensor.
//!
//! Entry points: [`Calibrator`] (`new` / `push` / `progress` / `solve`, with [`Config`],
//! [`Observation`], [`Progress`], [`Report`]); the parts are public for tests and tools:
//! [`ukf`] (vehicle-pose filter and smoother), [`extract`] (target extraction),
//! [`registration`] (joint GMM registration), [`solve`] (two-stage solve and observability),
//! [`direct`] (static overlapping-view mode).
//!
//! Conventions: transforms `a_from_b`; the vehicle frame is REP-103 (x forward, y left, z up);
//! the world frame is local metric (x east, y north, z up). SI units. Result:
//! `vehicle_from_lidar` per sensor and `reference_from_lidar` (sensor-to-sensor).
//!
//! Residuals. With `T_e,j` the vehicle pose of sweep `j`, `T_s^0` the initial extrinsic and
//! `E_s = T_s^0 T_s^-1` its error, sweep `j`'s world cloud is `T_e,j E_s T_e,j^-1` times the true
//! one. The registration returns `T_R,j` (model_from_world) and at the true errors
//! `T_g,j = T_R,j T_e,j E_s T_e,j^-1` is the same for every view. The solve minimises the robust
//! sum over all view pairs of `|T_g,i^-1 c - T_g,j^-1 c|^2` over the 8 corners `c` of the target's
//! bounding box ([`solve`]). The registration residuals are in [`registration`].
//!
//! Observability (spec B.6). On a straight drive the roll about the travel direction and all
//! sensor-to-vehicle translations are undetermined; pitch and yaw are determined. On a curve all
//! rotations are determined, x/y translations weakly, z never (planar motion). A pure circular arc
//! couples yaw with x/y translation; a U-turn with straight approach and exit breaks that.
//! Sensor-to-sensor transforms are determined on both when every sensor sees the target.
//! The solve finds the undetermined directions from the actual trajectory (eigen-analysis of the
//! Gauss-Newton Hessian, predicted standard deviation against a limit), holds them at the initial
//! value and reports them in [`Observability`]. [`Progress`] asks for a curve until the heading
//! has changed by `ready_min_heading_change_rad`.
//!
//! Pipeline of `solve` (motion mode): UKF + RTS smoother over all motion input, poses SLERPed to
//! every sweep (and every point when per-point times are given); target box (configured or
//! automatic); per round of `Config::registration_rounds` (coarse to fine): world clouds with
//! the current extrinsics, target extraction (the target and the ground in its box), joint
//! registration, two-stage solve, update. Before the last two rounds a sensor-level
//! point-to-plane refinement (private module `refine`) refines the sensor-to-sensor errors with
//! every view of a sensor moving rigidly with its extrinsic, each sensor against a surface model
//! of the other sensors' views and against the ground. After the first of them the round's solve
//! frees every error again (the refinement holds the reference sensor, and a reference that
//! still carries a common rotation error smears its own surface model across headings); the last
//! round's solve keeps the refined sensor-to-sensor errors and only estimates the common error.
//!
//! Heights. Sensors that see the target from different sides share its vertical faces but
//! little else; vertical faces say nothing about height, and the top faces are seen at grazing
//! angles, so a sensor's height relative to the others is weakly determined by the target (the
//! registration settled 10-35 cm off on some seeds, trading height against pitch). The ground
//! beside the target is one plane for all sensors: before and after the refinement every
//! sensor's height is set so its ground matches the reference's (a joint fit with one common
//! slope and one height per sensor), and after the solve a sensor whose ground still
//! disagrees by more than 5 cm is reported with a warning and the prior's height variance.
//! This assumes the ground within the target box is flat (a plane, any slope). A view's ground
//! that does not lie on the joint fit (RMS above 2 cm and 3 sigma: a RANSAC plane that caught the
//! foot of a target face) is dropped, and a sensor with ground in fewer than 3 views keeps none
//! (one or two views near the target put a left sensor's ground 2-7 cm off and moved its
//! height by that; 3-sensor seeds 21, 26, 27). The refinement
//! uses a sensor's ground residuals only from views whose ground is a patch at least 1 m wide,
//! and only for a sensor with five such views: a narrow strip at one range ties the height to
//! the tilt about the strip and, weighted by its many points, pulled a 10-view left sensor
//! 0.8 degree off (3-sensor seeds 13 and 15 of session 3). A sensor whose ground plane is
//! tilted against the reference's by more than 0.3 degree AND by more than 3.7 standard
//! deviations of the two plane normals (their fit covariances, with a 0.1 degree floor) is
//! reported and gets the prior's roll and pitch variance, relative and, for every sensor, to the
//! vehicle (sensors that see the target at different headings see a common roll / pitch error
//! as a tilt between their grounds).
//!
//! Cross-check. In the last round the two-stage solve is run a second time with the
//! sensor-to-sensor errors free (the per-view registration's answer) and compared with the
//! refinement's; the difference `d` per sensor is added to its covariances as `d d^T`, and a
//! difference above 0.5 degree or 8 cm is reported as not trustworthy.
//!
//! Restarts. A solve that these checks flag, or find suspect (a ground tilt above 0.3 degree at
//! 2-3.7 standard deviations), is run again from its own result, up to `max_restarts` times
//! (default 2): the coarse rounds can leave the rig with a common rotation error of about a
//! degree that the later rounds do not remove, and from a start within a degree they converge.
//! The first solve's flags stay in the report ("first solve: ..."), since a restart can pass
//! the checks and still be off, and the change between the first and the last solve joins both
//! covariances.
//!
//! Pose uncertainty. The extrinsics are relative to the vehicle poses the sweeps are referred
//! to; an error of those poses shared by a sensor's views (the smoothed heading a few
//! hundredths of a degree off through the drive) moves the extrinsic by that error, which the
//! registration cannot see. Each sensor's mean smoothed pose covariance over its sweeps joins
//! its covariance to the vehicle, and the sensor's plus the reference's join the relative
//! covariance (the sensors see the target at different times).
//!
//! The sensor-to-sensor covariance also carries the refinement's own covariance, cluster-robust
//! with the views as clusters (`H^-1 (sum_j g_j g_j^T + lag-1 terms) H^-1`): the points of one
//! view share its pose and model errors, so the point-count covariance would be far too small.
//!
//! Covariances are Gauss-Newton covariances scaled by the residual variance; the pair residuals
//! share views, so the naive pair covariance is multiplied by `M/2` (`M` views), which makes it
//! that of the equivalent per-view least-squares problem; consecutive views of a sensor are
//! correlated, so it is further multiplied by `(1 + rho) / (1 - rho)` for the lag-1
//! correlation `rho` of the view residuals (the AR(1) effective sample size,
//! [`solve::correlation_inflation`]).
#![deny(missing_docs)]

mod calibrator;
pub mod direct;
mod error;
pub mod extract;
mod mathx;
mod observation;
mod refine;
pub mod registration;
pub mod solve;
#[cfg(feature = "testing")]
pub mod testing;
pub mod ukf;

pub use calibrator::{
    Calibrator, Config, Estimate, InputCounts, Mode, Observability, Progress, Report, Residuals,
    TARGET_POINTS_PER_VIEW, TargetRegion, Termination, Usage,
};
pub use error::Error;
pub use observation::{
    Accepted, GnssMeasurement, ImuMeasurement, Observation, OdometryMeasurement, PoseMeasurement, Rejected, Sweep,
};
