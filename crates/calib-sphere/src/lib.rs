//! Sphere-target LiDAR-camera extrinsic calibration: estimates `camera_from_lidar`
//! (`p_camera = camera_from_lidar * p_lidar`) from scenes in which a ball of known radius is
//! seen by the camera and the LiDAR.
//!
//! # Entry points
//! - [`Calibrator`] (`new` / `push` / `progress` / `solve`): scene collection for a node or a
//!   bag: stillness, sweep accumulation, acceptance of scenes where both detections pass,
//!   coverage progress and the ready gate, and the final [`Report`].
//! - [`detect_sphere`]: image side (colour route and edge route, RANSAC ellipse, sub-pixel
//!   contour, 3-DoF centre fit on undistorted contour points, validity checks).
//! - [`detect_lidar_sphere`]: LiDAR side (per-ray medians, ROI, voxel grid, SOR, ground
//!   removal, clustering, RANSAC sphere of known radius, robust refinement).
//! - [`solve_extrinsic`]: Kabsch / RANSAC initialisation, robust LM on SE(3) with
//!   covariance-weighted residuals, outlier scenes, covariance, leave-one-out spread.
//! - [`conic`]: the exact sphere-contour conic and its inverse.
//!
//! # Conventions
//! Camera optical frame (x right, y down, z forward), LiDAR frame per REP-103; metres,
//! radians; pixel `(i, j)` has its centre at `(u, v) = (i, j)`. Covariances of the extrinsic
//! are of the right perturbation `T exp(xi)`, `xi = [rho; phi]` (calib-core).
//!
//! # Residuals
//! Image contour: Sampson distance of each undistorted contour point `q` (pixels of the
//! linear part K) to the conic `K^-T (c c^T - cos^2(alpha) I) K^-1` of the centre `C`
//! (`c = C/|C|`, `sin(alpha) = r/|C|`), Huber 1 px. LiDAR: `|p - X| - r` per point (or per-ray
//! median), Huber at 1.345 MAD-sigma. Extrinsic: `L_k^T (pi(R X_k + t) - m_k)` with
//! `L_k L_k^T = (S_m + J_pi R S_X R^T J_pi^T)^-1`, Cauchy 3.
//!
//! # Observability
//! One scene gives one centre pair (2 constraints through the projection). At least 4 scenes,
//! not collinear, with a moving ball; in practice 8-10 scenes spread over all image quadrants
//! and over near and far depths, so that rotation and translation decorrelate. Per-beam LiDAR
//! range / elevation biases do not average out over time: more scenes help, more sweeps per
//! scene do not.
#![deny(missing_docs)]
// `!(x > 0.0)` is used on purpose: it also rejects NaN, which `x <= 0.0` would let through.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

mod calibrator;
pub mod conic;
mod detect;
mod error;
mod extrinsic;
pub mod image;
mod lidar;

pub use calibrator::{
    Accepted, Calibrator, Config, Observation, Progress, RejectReason, Rejected, Report, Scene, quadrant_of,
};
pub use detect::{DetectorConfig, ImageDetection, ImageRejection, Route, detect_sphere, detect_sphere_candidates};
pub use error::SphereError;
pub use extrinsic::{
    CenterPair, ExtrinsicConfig, ExtrinsicSolution, InitMethod, LeaveOneOut, SceneResidual, check_geometry, epnp,
    solve_extrinsic,
};
pub use image::{Image, PixelFormat};
pub use lidar::{
    LidarConfig, LidarDetection, LidarRejection, Sweep, detect_lidar_sphere, per_ray_medians, refit_center,
    sphere_from_three_points,
};
