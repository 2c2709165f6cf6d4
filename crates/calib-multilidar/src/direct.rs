//! Static mode for rigs whose fields of view overlap while standing still: every non-reference
//! sensor is registered directly to the reference sensor's cloud (and, in later joint rounds, to
//! the union of all other sensors' clouds at their latest estimates) in the vehicle frame.
//!
//! Pipeline: ground-plane pre-alignment (roll, pitch and height about the ground; the OpenCalib
//! side LiDARs are pitched ~45 degrees but given level), then a coarse-to-fine robust
//! point-to-plane ICP: per voxel scale, target normals from a fixed k-neighbourhood (kd-tree),
//! correspondences gated at a multiple of the voxel, Cauchy weights whose scale follows the
//! residual MAD, Gauss-Newton steps until the step is below a threshold.
//!
//! Residual of source point `p` (sensor `s`) against target point `q` with normal `n`:
//! `r = n . (T_s p - q)` (or, symmetric, with `n` the mean of the target normal and the rotated
//! source normal), loss `c^2/2 ln(1 + r^2/c^2)`.
//!
//! The reference sensor holds the gauge: its extrinsic stays at its prior, so this mode yields
//! sensor-to-sensor transforms; sensor-to-vehicle is as good as the reference's prior.

use crate::extract::{ExtractConfig, Plane, fit_ground};
use crate::mathx::{iso_from_vec, local_plane, sym_eigen_sorted};
use calib_core::kdtree::KdTree;
use nalgebra::{Isometry3, Matrix3, Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};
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
    /// Voxel sizes of the coarse-to-fine ICP (m), one pass per entry, coarse first.
    pub voxel_schedule_m: Vec<f64>,
    /// Correspondence gate of each pass, as a multiple of its voxel size.
    pub gate_factor: f64,
    /// Neighbours of a target point used for its normal.
    pub normal_neighbours: usize,
    /// Planarity needed for a normal (smallest / middle eigenvalue of the neighbourhood); 1 =
    /// every neighbourhood gives a normal (as Open3D's point-to-plane ICP).
    pub planarity_ratio: f64,
    /// Weight every correspondence by the target's planarity `(l1 - l0) / l2` (eigenvalues
    /// ascending): neighbourhoods that are lines (one scan ring) give poorly defined normals.
    pub planarity_weight: bool,
    /// Symmetric point-to-plane (normal = mean of the target and the rotated source normal).
    pub symmetric: bool,
    /// Most Gauss-Newton iterations per pass.
    pub max_iterations: usize,
    /// A pass ends when the step `|[dt (m), dw (rad)]|` falls below this.
    pub converged_step: f64,
    /// Cauchy scale (m); 0 = from the residuals: 2.3849 x 1.4826 x median |r| (95 % efficiency
    /// at Gaussian noise), at least `cauchy_min_m`.
    pub cauchy_m: f64,
    /// Smallest Cauchy scale when it follows the residuals (m).
    pub cauchy_min_m: f64,
    /// Joint rounds: the first registers to the reference only; later ones to the union of all
    /// other sensors at their latest estimates, at the finest scale.
    pub rounds: usize,
    /// Residuals of neighbouring points are correlated (same surface, same beam): the
    /// covariance counts one independent residual per cell of this size (m).
    pub correlation_length_m: f64,
    /// Voxel size of the residual statistics before / after (m).
    pub stats_voxel_m: f64,
    /// Pairs farther than this are left out of the residual statistics (m).
    pub stats_max_distance_m: f64,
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
            // Studied on the OpenCalib rig (examples/opencalib_static.rs): ending at 0.1 m
            // roughly halved the right LiDAR's translation spread between scenes (4.7 -> 2.2 cm)
            // against ending at 0.2 m; the gate of 2.5 voxels and 20 neighbours are the
            // Open3D peer's settings.
            voxel_schedule_m: vec![0.8, 0.4, 0.2, 0.1],
            gate_factor: 2.5,
            normal_neighbours: 20,
            // No planarity gate: on the OpenCalib rig any gate (0.1 - 0.6) made the scenes
            // agree less (up to 0.37 deg / 4.8 cm against 0.22 deg / 3.0 cm); the Cauchy
            // weights already discount the neighbourhoods that are not planes.
            planarity_ratio: 1.0,
            planarity_weight: false,
            symmetric: false,
            max_iterations: 40,
            converged_step: 1e-6,
            cauchy_m: 0.0,
            cauchy_min_m: 0.02,
            rounds: 1,
            // Scan-line errors (beam angles, range bias) are shared over metres: with 3 m cells
            // the reported std matched the spread between the three OpenCalib scenes (1.0-1.4
            // cm vs ~0.7-1.2 cm from the spread; 0.05-0.08 deg vs 0.07-0.12 deg); 1 m cells
            // gave half that.
            correlation_length_m: 3.0,
            stats_voxel_m: 0.2,
            stats_max_distance_m: 0.5,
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

/// How one ICP pass ended.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PassTrace {
    /// Voxel size of the pass (m).
    pub voxel_m: f64,
    /// Gauss-Newton iterations run.
    pub iterations: usize,
    /// Norm of the last step `[dt (m), dw (rad)]`.
    pub last_step: f64,
    /// Correspondences in the last iteration.
    pub pairs: usize,
    /// Cauchy scale in the last iteration (m).
    pub cauchy_m: f64,
}

/// Result of the direct registration.
#[derive(Debug, Clone)]
pub struct DirectResult {
    /// Corrected `vehicle_from_lidar` (the reference unchanged).
    pub vehicle_from_lidar: Vec<Isometry3<f64>>,
    /// Covariance of each sensor's left correction `[t, rotation vector]` (zero for the
    /// reference): residual variance times the inverse Gauss-Newton information, inflated by
    /// the correspondences per correlation cell; the identity (1 m^2, 1 rad^2) where no ICP
    /// pass found enough correspondences.
    pub covariance: Vec<Matrix6<f64>>,
    /// Residuals of each non-reference sensor against the others, before.
    pub before: Vec<ResidualStats>,
    /// After.
    pub after: Vec<ResidualStats>,
    /// Per sensor: whether the ground-plane pre-alignment found both planes and was applied.
    pub ground_aligned: Vec<bool>,
    /// Per sensor: every ICP pass in order (empty for the reference).
    pub passes: Vec<Vec<PassTrace>>,
}

/// Voxel-grid downsampling (centroid per occupied voxel), by sorting keys: deterministic.
fn downsample(pts: &[Vector3<f64>], cell: f64) -> Vec<Vector3<f64>> {
    let key =
        |p: &Vector3<f64>| ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64, (p.z / cell).floor() as i64);
    let mut keyed: Vec<((i64, i64, i64), u32)> = pts.iter().enumerate().map(|(i, p)| (key(p), i as u32)).collect();
    keyed.sort_unstable();
    let mut out = Vec::new();
    let mut i = 0;
    while i < keyed.len() {
        let k = keyed[i].0;
        let mut s = Vector3::zeros();
        let mut n = 0usize;
        while i < keyed.len() && keyed[i].0 == k {
            s += pts[keyed[i].1 as usize];
            n += 1;
            i += 1;
        }
        out.push(s / n as f64);
    }
    out
}

/// Occupied cells of size `cell` among `pts`.
fn occupied_cells(pts: &[Vector3<f64>], cell: f64) -> usize {
    let mut keys: Vec<(i64, i64, i64)> = pts
        .iter()
        .map(|p| ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64, (p.z / cell).floor() as i64))
        .collect();
    keys.sort_unstable();
    keys.dedup();
    keys.len()
}

/// Unit normal and planarity `(l1 - l0) / l2` (eigenvalues ascending) of the tree point at
/// position `j` from its `k` neighbours; `None` where the neighbourhood is not planar enough.
fn normal_at(tree: &KdTree, j: usize, cfg: &DirectConfig, nb: &mut Vec<(f64, usize)>) -> Option<(Vector3<f64>, f64)> {
    let k = cfg.normal_neighbours.max(3);
    tree.knn(tree.point(j), k, nb);
    if nb.len() < k.min(5) {
        return None;
    }
    let c = nb.iter().map(|&(_, i)| tree.point(i)).sum::<Vector3<f64>>() / nb.len() as f64;
    let mut m = Matrix3::zeros();
    for &(_, i) in nb.iter() {
        let d = tree.point(i) - c;
        m += d * d.transpose();
    }
    let (ev, vecs) = sym_eigen_sorted(&(m / nb.len() as f64));
    // Written so that NaN eigenvalues count as not planar.
    let planar = ev[0] < cfg.planarity_ratio * ev[1];
    if !planar || ev[2] <= 0.0 {
        return None;
    }
    Some((vecs.column(0).into_owned(), ((ev[1] - ev[0]) / ev[2]).clamp(0.0, 1.0)))
}

/// A unit normal and its planarity, or `None` where the neighbourhood is not planar.
type Normal = Option<(Vector3<f64>, f64)>;

/// Target surface at one scale: downsampled points in a kd-tree, normals computed when a point
/// is first matched (most of a 360-degree reference cloud is never matched) and cached.
struct Surface {
    tree: KdTree,
    /// Per tree position: `None` = not computed yet, `Some(None)` = not planar.
    normal: Vec<Option<Normal>>,
    scratch: Vec<(f64, usize)>,
}

impl Surface {
    fn new(clouds: &[&[Vector3<f64>]], voxel: f64) -> Self {
        let all: Vec<Vector3<f64>> = clouds.iter().flat_map(|c| c.iter().copied()).collect();
        let tree = KdTree::new(&downsample(&all, voxel));
        let n = tree.len();
        Self { tree, normal: vec![None; n], scratch: Vec::new() }
    }

    /// Nearest point within the gate that has a normal: (point, normal, planarity).
    fn matched(
        &mut self,
        q: &Vector3<f64>,
        max_d2: f64,
        cfg: &DirectConfig,
    ) -> Option<(Vector3<f64>, Vector3<f64>, f64)> {
        let (j, _) = self.tree.nearest(q, max_d2)?;
        let n = match self.normal[j] {
            Some(n) => n,
            None => {
                let n = normal_at(&self.tree, j, cfg, &mut self.scratch);
                self.normal[j] = Some(n);
                n
            }
        }?;
        Some((*self.tree.point(j), n.0, if cfg.planarity_weight { n.1 } else { 1.0 }))
    }
}

/// Source cloud at one scale (sensor frame) with its normals (for the symmetric objective).
struct Source {
    pts: Vec<Vector3<f64>>,
    normal: Vec<Option<Vector3<f64>>>,
}

fn source(cloud: &[Vector3<f64>], voxel: f64, cfg: &DirectConfig) -> Source {
    let pts = downsample(cloud, voxel);
    let normal = if cfg.symmetric {
        // Tree order is not the order of `pts`: map positions back through `ids`.
        let tree = KdTree::new(&pts);
        let mut nb = Vec::new();
        let mut out = vec![None; pts.len()];
        for j in 0..tree.len() {
            out[tree.id(j)] = normal_at(&tree, j, cfg, &mut nb).map(|x| x.0);
        }
        out
    } else {
        vec![None; pts.len()]
    };
    Source { pts, normal }
}

fn stats(src: &[Vector3<f64>], t: &Isometry3<f64>, tgt: &mut Surface, max_d: f64, cfg: &DirectConfig) -> ResidualStats {
    let mut r = Vec::new();
    for p in src {
        let q = t.transform_point(&(*p).into()).coords;
        if let Some((x, n, _)) = tgt.matched(&q, max_d * max_d, cfg) {
            r.push(n.dot(&(q - x)));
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

/// Robust point-to-plane ICP of `src` (sensor frame) onto `tgt` from `t` at gate `max_d`;
/// returns the pass trace and the covariance of the last step (left perturbation; `None` when
/// no step could be solved): residual variance times the inverse information, times the
/// correspondences per correlation cell (neighbouring residuals share surface patch and beam
/// errors, so they are not independent).
fn icp_pass(
    src: &Source,
    tgt: &mut Surface,
    t: &mut Isometry3<f64>,
    voxel: f64,
    max_d: f64,
    cfg: &DirectConfig,
) -> (PassTrace, Option<Matrix6<f64>>) {
    let mut trace = PassTrace { voxel_m: voxel, ..PassTrace::default() };
    let mut cov = None;
    let mut pairs: Vec<(f64, Vector6<f64>, f64, Vector3<f64>)> = Vec::with_capacity(src.pts.len());
    let mut abs_r: Vec<f64> = Vec::with_capacity(src.pts.len());
    let max_d2 = max_d * max_d;
    for it in 0..cfg.max_iterations {
        pairs.clear();
        abs_r.clear();
        let c = t.translation.vector;
        for (p, pn) in src.pts.iter().zip(&src.normal) {
            let q = t.transform_point(&(*p).into()).coords;
            let Some((x, mut n, wp)) = tgt.matched(&q, max_d2, cfg) else { continue };
            if cfg.symmetric
                && let Some(pn) = pn
            {
                let rn = t.rotation * pn;
                let m = if rn.dot(&n) < 0.0 { n - rn } else { n + rn };
                let norm = m.norm();
                if norm > 1e-6 {
                    n = m / norm;
                }
            }
            let r = n.dot(&(q - x));
            let jr = (q - c).cross(&n);
            pairs.push((r, Vector6::new(n.x, n.y, n.z, jr.x, jr.y, jr.z), wp, q));
            abs_r.push(r.abs());
        }
        let cnt = pairs.len();
        if cnt < 6 {
            break;
        }
        let cauchy = if cfg.cauchy_m > 0.0 {
            cfg.cauchy_m
        } else {
            let mid = cnt / 2;
            let (_, med, _) = abs_r.select_nth_unstable_by(mid, f64::total_cmp);
            (2.3849 * 1.4826 * *med).max(cfg.cauchy_min_m)
        };
        let mut h = Matrix6::<f64>::zeros();
        let mut g = Vector6::<f64>::zeros();
        let mut wr2 = 0.0;
        for (r, jac, wp, _) in &pairs {
            let w = wp / (1.0 + (r / cauchy).powi(2));
            h += w * jac * jac.transpose();
            g += w * r * jac;
            wr2 += w * r * r;
        }
        let damp = 1e-9 * h.trace();
        let Some(ch) = (h + Matrix6::identity() * damp).cholesky() else { break };
        let dx = ch.solve(&(-g));
        cov = Some(ch.inverse() * (wr2 / (cnt as f64 - 6.0).max(1.0)));
        // Rotation about the sensor origin in the vehicle frame, then translation.
        let about = Isometry3::translation(c.x, c.y, c.z);
        let step = Isometry3::translation(dx[0], dx[1], dx[2])
            * about
            * iso_from_vec(&Vector6::new(0.0, 0.0, 0.0, dx[3], dx[4], dx[5]))
            * about.inverse();
        *t = step * *t;
        trace = PassTrace { voxel_m: voxel, iterations: it + 1, last_step: dx.norm(), pairs: cnt, cauchy_m: cauchy };
        if dx.norm() < cfg.converged_step {
            break;
        }
    }
    let q_pts: Vec<Vector3<f64>> = pairs.iter().map(|x| x.3).collect();
    let inflate = (q_pts.len() as f64 / occupied_cells(&q_pts, cfg.correlation_length_m).max(1) as f64).max(1.0);
    (trace, cov.map(|c| c * inflate))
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
    let mut est: Vec<Isometry3<f64>> = initial[..ns].to_vec();
    let in_vehicle = |s: usize, est: &[Isometry3<f64>], pts: &[Vector3<f64>]| -> Vec<Vector3<f64>> {
        pts.iter().map(|p| est[s].transform_point(&(*p).into()).coords).collect()
    };
    // Residual statistics: every non-reference sensor against all the others, at one voxel
    // size and gate, before and after.
    // Every neighbourhood gives a normal here (as in the Open3D peer's residual), whatever the
    // ICP's planarity gate.
    let stats_cfg = DirectConfig { planarity_ratio: 1.0, ..cfg.clone() };
    let stats_src: Vec<Vec<Vector3<f64>>> = clouds[..ns].iter().map(|c| downsample(c, cfg.stats_voxel_m)).collect();
    let all_stats = |est: &[Isometry3<f64>]| -> Vec<ResidualStats> {
        let v: Vec<Vec<Vector3<f64>>> = (0..ns).map(|o| in_vehicle(o, est, &stats_src[o])).collect();
        (0..ns)
            .map(|s| {
                if s == reference || ns < 2 {
                    return ResidualStats::default();
                }
                let others: Vec<&[Vector3<f64>]> = (0..ns).filter(|&o| o != s).map(|o| v[o].as_slice()).collect();
                stats(
                    &stats_src[s],
                    &est[s],
                    &mut Surface::new(&others, cfg.stats_voxel_m),
                    cfg.stats_max_distance_m,
                    &stats_cfg,
                )
            })
            .collect()
    };
    let before = all_stats(&est);
    let mut ground_aligned = vec![false; ns];
    if cfg.ground_align && reference < ns {
        let mut rng = ChaCha8Rng::seed_from_u64(GROUND_SEED);
        let ref_pts = in_vehicle(reference, &est, &clouds[reference]);
        if let Some(rp) = ground_plane(&ref_pts, &est[reference].translation.vector, cfg, &mut rng) {
            for s in (0..ns).filter(|&s| s != reference) {
                if let Some(c) = ground_correction(&clouds[s], &est[s], &rp, cfg, &mut rng) {
                    est[s] = c * est[s];
                    ground_aligned[s] = true;
                }
            }
        }
    }
    // Where no pass could solve (no overlap), nothing is determined: 1 m^2 and 1 rad^2.
    let mut covariance: Vec<Matrix6<f64>> =
        (0..ns).map(|s| if s == reference { Matrix6::zeros() } else { Matrix6::identity() }).collect();
    let mut passes = vec![Vec::new(); ns];
    let Some(&finest) = cfg.voxel_schedule_m.last() else {
        let after = all_stats(&est);
        return DirectResult { vehicle_from_lidar: est, covariance, before, after, ground_aligned, passes };
    };
    if reference < ns {
        // Round 0: every sensor against the reference, coarse to fine (one target per scale).
        let ref_pts = in_vehicle(reference, &est, &clouds[reference]);
        for &voxel in &cfg.voxel_schedule_m {
            let mut tgt = Surface::new(&[&ref_pts], voxel);
            for s in (0..ns).filter(|&s| s != reference) {
                let src = source(&clouds[s], voxel, cfg);
                let (tr, c) = icp_pass(&src, &mut tgt, &mut est[s], voxel, cfg.gate_factor * voxel, cfg);
                passes[s].push(tr);
                if let Some(c) = c {
                    covariance[s] = c;
                }
            }
        }
        // Later rounds: against the union of the others at their latest estimates, finest scale.
        let fine: Vec<Source> = (0..ns).map(|s| source(&clouds[s], finest, cfg)).collect();
        for _ in 1..cfg.rounds {
            for s in (0..ns).filter(|&s| s != reference) {
                let v: Vec<Vec<Vector3<f64>>> =
                    (0..ns).filter(|&o| o != s).map(|o| in_vehicle(o, &est, &clouds[o])).collect();
                let refs: Vec<&[Vector3<f64>]> = v.iter().map(Vec::as_slice).collect();
                let mut tgt = Surface::new(&refs, finest);
                let (tr, c) = icp_pass(&fine[s], &mut tgt, &mut est[s], finest, cfg.gate_factor * finest, cfg);
                passes[s].push(tr);
                if let Some(c) = c {
                    covariance[s] = c;
                }
            }
        }
    }
    let after = all_stats(&est);
    DirectResult { vehicle_from_lidar: est, covariance, before, after, ground_aligned, passes }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;
    use rand_distr::{Distribution, StandardNormal};

    /// A rectangle: centre, two half-edge vectors.
    type Rect = (Vector3<f64>, Vector3<f64>, Vector3<f64>);

    /// A road scene in the vehicle frame (top LiDAR at the origin, ground 1.8 m below): ground,
    /// building faces on both sides and ahead, two boxes, a slanted ramp; every side LiDAR sees
    /// normals along x, y and z.
    fn scene() -> Vec<Rect> {
        let v = Vector3::new;
        vec![
            (v(0.0, 0.0, -1.8), v(18.0, 0.0, 0.0), v(0.0, 18.0, 0.0)),
            (v(0.0, 9.0, 1.0), v(15.0, 0.0, 0.0), v(0.0, 0.0, 2.8)),
            (v(0.0, -8.0, 1.0), v(15.0, 0.0, 0.0), v(0.0, 0.0, 2.8)),
            (v(14.0, 0.0, 1.0), v(0.0, 12.0, 0.0), v(0.0, 0.0, 2.8)),
            (v(3.0, 4.0, -0.8), v(1.0, 0.0, 0.0), v(0.0, 0.0, 1.0)),
            (v(4.0, 5.0, -0.8), v(0.0, 1.0, 0.0), v(0.0, 0.0, 1.0)),
            (v(-3.0, -4.0, -0.8), v(1.0, 0.0, 0.0), v(0.0, 0.0, 1.0)),
            (v(-2.0, -5.0, -0.8), v(0.0, 1.0, 0.0), v(0.0, 0.0, 1.0)),
            (v(-6.0, 5.0, -1.0), v(2.0, 0.0, 0.8), v(0.0, 2.0, 0.0)),
            (v(-6.0, -5.0, -1.0), v(2.0, 0.0, -0.8), v(0.0, 2.0, 0.0)),
        ]
    }

    /// `n` points of the scene seen by a LiDAR at `pose` (within 25 m; side LiDARs only in
    /// front, sensor x > 0), 1 cm noise along the ray, in the sensor frame.
    fn sample(pose: &Isometry3<f64>, n: usize, front_only: bool, rng: &mut ChaCha8Rng) -> Vec<Vector3<f64>> {
        let rects = scene();
        let areas: Vec<f64> = rects.iter().map(|r| r.1.cross(&r.2).norm()).collect();
        let total: f64 = areas.iter().sum();
        let mut out = Vec::new();
        while out.len() < n {
            let mut a = rng.random::<f64>() * total;
            let mut k = 0;
            while k + 1 < rects.len() && a > areas[k] {
                a -= areas[k];
                k += 1;
            }
            let (c, u, v) = rects[k];
            let w = c + u * rng.random_range(-1.0..1.0) + v * rng.random_range(-1.0..1.0);
            let p = pose.inverse_transform_point(&w.into()).coords;
            if p.norm() > 25.0 || p.norm() < 1.0 || (front_only && p.x < 0.0) {
                continue;
            }
            let noise: f64 = StandardNormal.sample(rng);
            out.push(p * (1.0 + 0.01 * noise / p.norm()));
        }
        out
    }

    fn rig() -> Vec<Isometry3<f64>> {
        let r = |roll: f64, pitch: f64, yaw: f64| {
            UnitQuaternion::from_euler_angles(roll.to_radians(), pitch.to_radians(), yaw.to_radians())
        };
        vec![
            Isometry3::identity(),
            Isometry3::from_parts(Translation3::new(-0.07, 0.63, -0.35), r(-4.0, 30.0, 92.0)),
            Isometry3::from_parts(Translation3::new(0.0, -0.46, -0.47), r(-0.5, 30.0, -86.0)),
        ]
    }

    fn clouds(truth: &[Isometry3<f64>], seed: u64) -> Vec<Vec<Vector3<f64>>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        vec![
            sample(&truth[0], 30_000, false, &mut rng),
            sample(&truth[1], 9_000, true, &mut rng),
            sample(&truth[2], 9_000, true, &mut rng),
        ]
    }

    fn err(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
        ((a.inverse() * b).rotation.angle().to_degrees(), (a.translation.vector - b.translation.vector).norm())
    }

    /// Side LiDARs pitched 30 degrees down, given as level with yaw 2 degrees and lever arms
    /// 8-10 cm off (as the OpenCalib guess): the ground pre-alignment and the ICP recover them.
    #[test]
    fn static_rig_from_level_guess() {
        let truth = rig();
        let cl = clouds(&truth, 11);
        let guess = |t: &Isometry3<f64>, dyaw: f64, dt: Vector3<f64>| {
            let (roll, _, yaw) = t.rotation.euler_angles();
            let _ = roll;
            Isometry3::from_parts(
                Translation3::from(t.translation.vector + dt),
                UnitQuaternion::from_euler_angles(0.0, 0.0, yaw + dyaw.to_radians()),
            )
        };
        let init = vec![
            truth[0],
            guess(&truth[1], 2.0, Vector3::new(0.06, -0.05, 0.03)),
            guess(&truth[2], -2.0, Vector3::new(-0.05, 0.07, -0.04)),
        ];
        let r = register_direct(&cl, &init, 0, &DirectConfig::default());
        assert_eq!(r.vehicle_from_lidar[0], truth[0], "the reference holds the gauge");
        for s in 1..3 {
            let (dr0, dt0) = err(&init[s], &truth[s]);
            let (dr, dt) = err(&r.vehicle_from_lidar[s], &truth[s]);
            let std_r =
                (r.covariance[s][(3, 3)] + r.covariance[s][(4, 4)] + r.covariance[s][(5, 5)]).sqrt().to_degrees();
            let std_t = (r.covariance[s][(0, 0)] + r.covariance[s][(1, 1)] + r.covariance[s][(2, 2)]).sqrt();
            eprintln!(
                "sensor {s}: {dr0:.2} deg {:.1} cm -> {dr:.4} deg {:.2} cm (std {std_r:.4} deg {:.2} cm); rms {:.4} -> {:.4} m; {:?}",
                dt0 * 100.0,
                dt * 100.0,
                std_t * 100.0,
                r.before[s].rms_m,
                r.after[s].rms_m,
                r.passes[s]
            );
            assert!(r.ground_aligned[s], "sensor {s}: ground pre-alignment not applied");
            // 1 cm range noise on thousands of points: a converged fit is within hundredths of a
            // degree and millimetres; the bounds (0.1 deg, 1 cm) are 10x that and 300x / 10x
            // below the start (30 deg, 10 cm).
            assert!(dr < 0.1 && dt < 0.01, "sensor {s}: {dr:.4} deg {:.2} cm off", dt * 100.0);
            // Honest covariance: finite, not zero, and the error within 5 sigma.
            assert!(std_r.is_finite() && std_r > 0.0 && dr < 5.0 * std_r.max(0.005), "sensor {s}: std {std_r} deg");
            assert!(std_t.is_finite() && std_t > 0.0 && dt < 5.0 * std_t.max(0.0005), "sensor {s}: std {std_t} m");
            assert!(r.after[s].rms_m < 0.03 && r.after[s].rms_m < r.before[s].rms_m, "sensor {s}: {:?}", r.after[s]);
            let last = r.passes[s].last().copied().unwrap_or_default();
            assert!(last.last_step < 1e-4, "sensor {s}: finest pass did not converge: {last:?}");
        }
        // Deterministic: the same input gives the same output, bit for bit.
        let again = register_direct(&cl, &init, 0, &DirectConfig::default());
        assert_eq!(again.vehicle_from_lidar, r.vehicle_from_lidar);
    }

    /// Started at the truth, the registration stays there (no drift from voxel centroids or
    /// normals).
    #[test]
    fn static_rig_started_at_truth_stays() {
        let truth = rig();
        let cl = clouds(&truth, 12);
        let r = register_direct(&cl, &truth, 0, &DirectConfig::default());
        for (s, t) in truth.iter().enumerate().skip(1) {
            let (dr, dt) = err(&r.vehicle_from_lidar[s], t);
            eprintln!("sensor {s}: {dr:.4} deg {:.2} cm", dt * 100.0);
            // Same noise argument as above; 0.05 deg is the "no drift" bound.
            assert!(dr < 0.05 && dt < 0.01, "sensor {s}: moved {dr:.4} deg {:.2} cm", dt * 100.0);
        }
    }

    /// A sensor without points (or without overlap) keeps its guess and reports nothing
    /// determined, instead of a confident covariance; the others are unaffected.
    #[test]
    fn sensor_without_points_is_undetermined() {
        let truth = rig();
        let mut cl = clouds(&truth, 13);
        cl[2].clear();
        let r = register_direct(&cl, &truth, 0, &DirectConfig::default());
        assert_eq!(r.vehicle_from_lidar[2], truth[2]);
        assert!(!r.ground_aligned[2]);
        assert_eq!(r.covariance[2], Matrix6::identity());
        assert_eq!(r.after[2].count, 0);
        let (dr, dt) = err(&r.vehicle_from_lidar[1], &truth[1]);
        assert!(dr < 0.05 && dt < 0.01, "sensor 1: {dr:.4} deg {:.2} cm", dt * 100.0);
    }
}
