//! Static mode for rigs whose fields of view overlap while standing still: every non-reference
//! sensor is registered directly to the union of the other sensors' clouds (vehicle frame) by a
//! robust (Cauchy) point-to-plane ICP, in a few joint rounds so each sensor sees the others'
//! latest estimates. The reference sensor holds the gauge: its extrinsic stays at its prior, so
//! this mode yields sensor-to-sensor transforms; sensor-to-vehicle is as good as the reference's
//! prior.
//!
//! Residual of source point `p` (sensor `s`) against target point `q` with normal `n`:
//! `r = n . (T_s p - q)`, loss `c^2/2 ln(1 + r^2/c^2)`.

use crate::extract::{ExtractConfig, Plane, fit_ground};
use crate::mathx::{Grid, iso_from_vec, local_plane, voxel_downsample};
use nalgebra::{Isometry3, Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Seed of the ground-plane RANSAC (fixed: the mode is deterministic).
const GROUND_SEED: u64 = 0x006c_6964_6172;
/// Most points given to the ground RANSAC (evenly strided).
const GROUND_MAX_POINTS: usize = 6000;
/// RANSAC iterations of the ground fit.
const GROUND_ITERATIONS: usize = 400;
/// A ground plane needs this share of the sampled points as inliers.
const GROUND_MIN_INLIER_SHARE: f64 = 0.15;

/// Ground plane of `pts` (vehicle frame through `est`, sensor origin `origin`): `n . x = d`.
fn ground_plane(
    pts: &[Vector3<f64>],
    origin: &Vector3<f64>,
    cfg: &DirectConfig,
    rng: &mut ChaCha8Rng,
) -> Option<Plane> {
    let r2 = cfg.ground_max_range_m.powi(2);
    let near: Vec<Vector3<f64>> =
        pts.iter().filter(|p| (p.x - origin.x).powi(2) + (p.y - origin.y).powi(2) <= r2).copied().collect();
    let stride = near.len().div_ceil(GROUND_MAX_POINTS).max(1);
    let sample: Vec<Vector3<f64>> = near.iter().step_by(stride).copied().collect();
    let ecfg = ExtractConfig {
        ground_distance_m: cfg.ground_distance_m,
        ground_max_tilt_rad: cfg.ground_max_tilt_rad,
        ransac_iterations: GROUND_ITERATIONS,
        ..ExtractConfig::default()
    };
    let plane = fit_ground(&sample, &ecfg, rng)?;
    let inliers = sample.iter().filter(|p| (plane.normal.dot(p) - plane.d).abs() < cfg.ground_distance_m).count();
    // Refine on the inliers (least squares) so the normal is not that of three points.
    let inl: Vec<Vector3<f64>> =
        sample.iter().filter(|p| (plane.normal.dot(p) - plane.d).abs() < cfg.ground_distance_m).copied().collect();
    if (inliers as f64) < GROUND_MIN_INLIER_SHARE * sample.len() as f64 {
        return None;
    }
    let (c, mut n, _) = local_plane(&inl)?;
    if n.dot(&plane.normal) < 0.0 {
        n = -n;
    }
    Some(Plane { normal: n, d: n.dot(&c) })
}

/// Left correction that turns sensor `s`'s ground plane (vehicle frame through `est`) onto the
/// reference's, rotating about the sensor origin and shifting along the normal.
fn ground_correction(
    cloud: &[Vector3<f64>],
    est: &Isometry3<f64>,
    reference: &Plane,
    cfg: &DirectConfig,
    rng: &mut ChaCha8Rng,
) -> Option<Isometry3<f64>> {
    let pts: Vec<Vector3<f64>> = cloud.iter().map(|p| est.transform_point(&(*p).into()).coords).collect();
    let t = est.translation.vector;
    let own = ground_plane(&pts, &t, cfg, rng)?;
    let q = UnitQuaternion::rotation_between(&own.normal, &reference.normal)?;
    let shift = reference.d - (reference.normal.dot(&t) + own.d - own.normal.dot(&t));
    Some(Translation3::from(reference.normal * shift) * Translation3::from(t) * q * Translation3::from(-t))
}

/// Settings of the direct registration.
#[derive(Debug, Clone, PartialEq)]
pub struct DirectConfig {
    /// Voxel size for the source points (m).
    pub source_voxel_m: f64,
    /// Voxel size of the target (normal) cloud (m).
    pub target_voxel_m: f64,
    /// Neighbourhood radius for normals (m).
    pub normal_radius_m: f64,
    /// Correspondence distance schedule (m), one ICP pass per entry.
    pub max_distance_m: Vec<f64>,
    /// ICP iterations per pass.
    pub iterations: usize,
    /// Cauchy scale (m).
    pub cauchy_m: f64,
    /// Joint rounds over all sensors.
    pub rounds: usize,
    /// Planarity needed for a target normal (smallest / middle eigenvalue).
    pub planarity_ratio: f64,
    /// Align every sensor's ground plane with the reference's before the ICP (roll, pitch and
    /// height about the ground; corrects initial guesses that are tens of degrees off, as the
    /// OpenCalib rig's side LiDARs, pitched down about 45 degrees but given as level).
    pub ground_align: bool,
    /// Largest tilt of the ground plane, as seen through the initial guess, accepted (rad).
    pub ground_max_tilt_rad: f64,
    /// RANSAC inlier distance of the ground plane (m); road surfaces are not flat to 3 cm.
    pub ground_distance_m: f64,
    /// Only points within this horizontal distance of the sensor are used for the ground (m).
    pub ground_max_range_m: f64,
}

impl Default for DirectConfig {
    fn default() -> Self {
        Self {
            source_voxel_m: 0.2,
            target_voxel_m: 0.2,
            // Road-scene rings are ~1 m apart on the ground: a smaller radius sees one ring
            // (a line) and gives no normal.
            normal_radius_m: 1.0,
            max_distance_m: vec![1.0, 0.5, 0.3, 0.2],
            iterations: 12,
            cauchy_m: 0.1,
            rounds: 3,
            planarity_ratio: 0.1,
            ground_align: true,
            ground_max_tilt_rad: 60f64.to_radians(),
            ground_distance_m: 0.08,
            ground_max_range_m: 20.0,
        }
    }
}

/// Point-to-plane residual statistics (m).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ResidualStats {
    /// Number of correspondences.
    pub count: usize,
    /// Root mean square residual.
    pub rms_m: f64,
    /// Median absolute residual.
    pub median_abs_m: f64,
}

/// Result of the direct registration.
#[derive(Debug, Clone)]
pub struct DirectResult {
    /// Corrected `vehicle_from_lidar` (the reference unchanged).
    pub vehicle_from_lidar: Vec<Isometry3<f64>>,
    /// Covariance of each sensor's left correction `[t, rotation vector]` (zero for the reference).
    pub covariance: Vec<Matrix6<f64>>,
    /// Residuals of each non-reference sensor against the others, before.
    pub before: Vec<ResidualStats>,
    /// After.
    pub after: Vec<ResidualStats>,
    /// Per sensor: whether the ground-plane pre-alignment found both planes and was applied.
    pub ground_aligned: Vec<bool>,
}

struct Target {
    pts: Vec<Vector3<f64>>,
    normals: Vec<Option<Vector3<f64>>>,
}

fn build_target(clouds: &[Vec<Vector3<f64>>], cfg: &DirectConfig) -> Target {
    let all: Vec<Vector3<f64>> = clouds.iter().flatten().copied().collect();
    let pts = voxel_downsample(&all, cfg.target_voxel_m);
    let grid = Grid::new(&pts, cfg.normal_radius_m);
    let r2 = cfg.normal_radius_m.powi(2);
    let normals = pts
        .iter()
        .map(|p| {
            let mut nb = Vec::new();
            grid.for_each_near(p, |j| {
                if (pts[j] - p).norm_squared() <= r2 {
                    nb.push(pts[j]);
                }
            });
            let (_, n, ev) = local_plane(&nb)?;
            (nb.len() >= 5 && ev[0] < cfg.planarity_ratio * ev[1]).then_some(n)
        })
        .collect();
    Target { pts, normals }
}

fn nearest(grid: &Grid, tgt: &Target, q: &Vector3<f64>, max_d: f64) -> Option<usize> {
    let mut best = None;
    let mut bd = max_d * max_d;
    grid.for_each_near(q, |j| {
        let d = (tgt.pts[j] - q).norm_squared();
        if d < bd && tgt.normals[j].is_some() {
            bd = d;
            best = Some(j);
        }
    });
    best
}

fn stats(src: &[Vector3<f64>], t: &Isometry3<f64>, tgt: &Target, max_d: f64) -> ResidualStats {
    let grid = Grid::new(&tgt.pts, max_d);
    let mut r = Vec::new();
    for p in src {
        let q = t.transform_point(&(*p).into()).coords;
        if let Some(j) = nearest(&grid, tgt, &q, max_d)
            && let Some(n) = tgt.normals[j]
        {
            r.push(n.dot(&(q - tgt.pts[j])));
        }
    }
    let count = r.len();
    if count == 0 {
        return ResidualStats::default();
    }
    let rms_m = (r.iter().map(|x| x * x).sum::<f64>() / count as f64).sqrt();
    let abs: Vec<f64> = r.iter().map(|x| x.abs()).collect();
    ResidualStats { count, rms_m, median_abs_m: crate::mathx::median(&abs) }
}

/// Robust point-to-plane ICP of `src` (sensor frame) onto `tgt`, from `t0`; returns the pose and
/// the Gauss-Newton covariance of the last step (left perturbation).
fn icp(src: &[Vector3<f64>], tgt: &Target, t0: &Isometry3<f64>, cfg: &DirectConfig) -> (Isometry3<f64>, Matrix6<f64>) {
    let mut t = *t0;
    let mut cov = Matrix6::zeros();
    for &max_d in &cfg.max_distance_m {
        let grid = Grid::new(&tgt.pts, max_d);
        for _ in 0..cfg.iterations {
            let mut h = Matrix6::<f64>::zeros();
            let mut g = Vector6::<f64>::zeros();
            let mut wr2 = 0.0;
            let mut cnt = 0usize;
            let c = t.translation.vector;
            for p in src {
                let q = t.transform_point(&(*p).into()).coords;
                let Some(j) = nearest(&grid, tgt, &q, max_d) else { continue };
                let Some(n) = tgt.normals[j] else { continue };
                let r = n.dot(&(q - tgt.pts[j]));
                let w = 1.0 / (1.0 + (r / cfg.cauchy_m).powi(2));
                let jr = (q - c).cross(&n);
                let jac = Vector6::new(n.x, n.y, n.z, jr.x, jr.y, jr.z);
                h += w * jac * jac.transpose();
                g += w * r * jac;
                wr2 += w * r * r;
                cnt += 1;
            }
            if cnt < 6 {
                break;
            }
            let damp = 1e-9 * h.trace();
            let Some(ch) = (h + Matrix6::identity() * damp).cholesky() else { break };
            let dx = ch.solve(&(-g));
            cov = ch.inverse() * (wr2 / (cnt as f64 - 6.0).max(1.0));
            // Rotation about the sensor origin in the vehicle frame, then translation.
            let about = Isometry3::translation(c.x, c.y, c.z);
            let step = Isometry3::translation(dx[0], dx[1], dx[2])
                * about
                * iso_from_vec(&Vector6::new(0.0, 0.0, 0.0, dx[3], dx[4], dx[5]))
                * about.inverse();
            t = step * t;
            if dx.norm() < 1e-8 {
                break;
            }
        }
    }
    (t, cov)
}

/// Registers the sensors of a static rig with overlapping views. `clouds[s]` are in sensor `s`'s
/// own frame; `initial[s]` is its `vehicle_from_lidar` guess.
pub fn register_direct(
    clouds: &[Vec<Vector3<f64>>],
    initial: &[Isometry3<f64>],
    reference: usize,
    cfg: &DirectConfig,
) -> DirectResult {
    let ns = clouds.len().min(initial.len());
    let src: Vec<Vec<Vector3<f64>>> = clouds.iter().map(|c| voxel_downsample(c, cfg.source_voxel_m)).collect();
    let mut est: Vec<Isometry3<f64>> = initial[..ns].to_vec();
    let in_vehicle = |s: usize, est: &[Isometry3<f64>]| -> Vec<Vector3<f64>> {
        clouds[s].iter().map(|p| est[s].transform_point(&(*p).into()).coords).collect()
    };
    let others = |s: usize, est: &[Isometry3<f64>]| -> Target {
        let v: Vec<Vec<Vector3<f64>>> = (0..ns).filter(|&o| o != s).map(|o| in_vehicle(o, est)).collect();
        build_target(&v, cfg)
    };
    // Residual statistics use the first (widest) correspondence distance so "before" and
    // "after" count comparable pairs.
    let final_d = cfg.max_distance_m.first().copied().unwrap_or(0.5);
    let before: Vec<ResidualStats> = (0..ns).map(|s| stats(&src[s], &est[s], &others(s, &est), final_d)).collect();
    let mut ground_aligned = vec![false; ns];
    if cfg.ground_align && reference < ns {
        let mut rng = ChaCha8Rng::seed_from_u64(GROUND_SEED);
        let ref_pts = in_vehicle(reference, &est);
        if let Some(rp) = ground_plane(&ref_pts, &est[reference].translation.vector, cfg, &mut rng) {
            for s in (0..ns).filter(|&s| s != reference) {
                if let Some(c) = ground_correction(&clouds[s], &est[s], &rp, cfg, &mut rng) {
                    est[s] = c * est[s];
                    ground_aligned[s] = true;
                }
            }
        }
    }
    let mut covariance = vec![Matrix6::zeros(); ns];
    for round in 0..cfg.rounds {
        for s in 0..ns {
            if s == reference {
                continue;
            }
            // The first round registers against the reference only (the others are still off).
            let tgt = if round == 0 { build_target(&[in_vehicle(reference, &est)], cfg) } else { others(s, &est) };
            let (t, c) = icp(&src[s], &tgt, &est[s], cfg);
            est[s] = t;
            covariance[s] = c;
        }
    }
    let after: Vec<ResidualStats> = (0..ns).map(|s| stats(&src[s], &est[s], &others(s, &est), final_d)).collect();
    DirectResult { vehicle_from_lidar: est, covariance, before, after, ground_aligned }
}
