//! LiDAR side: per-ray medians of a static accumulation, ROI, voxel grid, statistical outlier
//! removal, ground-plane removal, Euclidean clustering, RANSAC sphere of known radius
//! (3-point minimal solver), robust known-radius refinement and the centre covariance
//! (spec A.4, "recommended robust alternative").
//!
//! Frame: the LiDAR frame of the cloud (REP-103, x forward). Units: m.
use std::fmt;

use calib_core::lm::{self, LeastSquaresProblem, LmConfig};
use calib_core::robust::RobustLoss;
use calib_core::stats;
use nalgebra::{DMatrix, DVector, Matrix3, Vector3, Vector4};
use rand::Rng;

use crate::error::SphereError;

type HashMap<K, V> = calib_core::hash::IntHashMap<K, V>;

/// One LiDAR sweep. `ray_ids` (one per point), when given, identify the firing direction
/// (beam x column for a spinning sensor, pixel index for a solid-state one); they let a
/// static accumulation be reduced to one median point per ray.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Sweep {
    /// Points, LiDAR frame, m. Non-finite points are ignored.
    pub points: Vec<Vector3<f64>>,
    /// Optional ray identifiers, same length as `points`.
    pub ray_ids: Option<Vec<u32>>,
}

/// Settings of the LiDAR sphere detector.
#[derive(Clone, Debug, PartialEq)]
pub struct LidarConfig {
    /// Sphere radius, m.
    pub radius_m: f64,
    /// ROI: keep points with x greater than this, m (`None`: no half-space cut).
    pub roi_min_x_m: Option<f64>,
    /// ROI: minimum range, m.
    pub roi_min_range_m: f64,
    /// ROI: maximum range, m.
    pub roi_max_range_m: f64,
    /// Voxel size used for segmentation, m.
    pub voxel_m: f64,
    /// Neighbours of the statistical outlier removal (0 disables it).
    pub sor_neighbours: usize,
    /// A voxel is an outlier if its mean neighbour distance exceeds mean + ratio * std.
    pub sor_std_ratio: f64,
    /// Ground plane inlier distance, m.
    pub ground_distance_m: f64,
    /// Largest tilt of the ground normal from the LiDAR z axis, degrees.
    pub ground_max_tilt_deg: f64,
    /// Minimum fraction of voxels on the plane to call it ground.
    pub ground_min_fraction: f64,
    /// Euclidean clustering tolerance, m.
    pub cluster_tolerance_m: f64,
    /// Minimum voxels in a cluster.
    pub min_cluster_voxels: usize,
    /// RANSAC draws per cluster.
    pub ransac_iterations: usize,
    /// RANSAC inlier distance to the sphere surface, m.
    pub inlier_m: f64,
    /// Minimum inlier points of an accepted sphere.
    pub min_inliers: usize,
    /// Minimum fraction of inliers among the points near the sphere (purity).
    pub min_purity: f64,
    /// Free-radius check: accepted if |r_free - r| is below this or below 4 sigma, m.
    pub free_radius_tol_m: f64,
    /// Drop returns with incidence above this before the final fit (limb mixed pixels), deg.
    pub max_incidence_deg: f64,
    /// Two returns of a sweep pair belong to the same ray if their directions differ by less
    /// than this (used when no ray ids are given), rad.
    pub ray_merge_rad: f64,
    /// Minimum returns of a ray for a per-ray median.
    pub min_returns_per_ray: usize,
}

impl Default for LidarConfig {
    fn default() -> Self {
        Self {
            radius_m: 0.1,
            roi_min_x_m: Some(0.0),
            roi_min_range_m: 0.5,
            roi_max_range_m: 8.0,
            voxel_m: 0.03,
            sor_neighbours: 8,
            sor_std_ratio: 3.0,
            ground_distance_m: 0.05,
            ground_max_tilt_deg: 20.0,
            ground_min_fraction: 0.1,
            cluster_tolerance_m: 0.1,
            min_cluster_voxels: 4,
            ransac_iterations: 300,
            inlier_m: 0.02,
            min_inliers: 12,
            min_purity: 0.6,
            free_radius_tol_m: 0.025,
            max_incidence_deg: 72.0,
            ray_merge_rad: 1e-3,
            min_returns_per_ray: 3,
        }
    }
}

impl LidarConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<(), SphereError> {
        let bad = |field, value, why| Err(SphereError::InvalidConfig { field, value, why });
        if !(self.radius_m > 0.0) {
            return bad("lidar.radius_m", self.radius_m, "must be > 0");
        }
        if !(self.voxel_m > 0.0) {
            return bad("lidar.voxel_m", self.voxel_m, "must be > 0");
        }
        if !(self.roi_max_range_m > self.roi_min_range_m) {
            return bad("lidar.roi_max_range_m", self.roi_max_range_m, "must exceed roi_min_range_m");
        }
        if !(self.inlier_m > 0.0) {
            return bad("lidar.inlier_m", self.inlier_m, "must be > 0");
        }
        if !(self.cluster_tolerance_m > 0.0) {
            return bad("lidar.cluster_tolerance_m", self.cluster_tolerance_m, "must be > 0");
        }
        Ok(())
    }
}

/// A detected sphere in a LiDAR accumulation.
#[derive(Clone, Debug, PartialEq)]
pub struct LidarDetection {
    /// Centre, LiDAR frame, m.
    pub center_m: Vector3<f64>,
    /// Its covariance, m^2.
    pub center_cov: Matrix3<f64>,
    /// Free-radius estimate, m.
    pub free_radius_m: f64,
    /// RMS distance of the inliers to the known-radius sphere, m.
    pub rms_m: f64,
    /// Inlier points used in the final fit.
    pub inliers: usize,
    /// Whether per-ray medians were used.
    pub per_ray_medians: bool,
    /// Points entering the segmentation (after ROI).
    pub roi_points: usize,
}

/// Why a cloud gave no usable sphere.
#[derive(Clone, Debug, PartialEq)]
pub enum LidarRejection {
    /// No finite point.
    EmptyCloud,
    /// No point left in the region of interest.
    EmptyRoi,
    /// Nothing left after ground removal / clustering.
    NoCluster,
    /// Clusters exist, no sphere of the known radius in any of them.
    NoSphere,
    /// A sphere was found but its free radius disagrees with the known one.
    WrongRadius {
        /// Free-radius estimate, m.
        free_radius_m: f64,
        /// Known radius, m.
        radius_m: f64,
    },
    /// More than one sphere.
    MultipleSpheres {
        /// Count.
        count: usize,
    },
}

impl LidarRejection {
    /// Short stable key for counting.
    pub fn key(&self) -> &'static str {
        match self {
            LidarRejection::EmptyCloud => "lidar: empty cloud",
            LidarRejection::EmptyRoi => "lidar: nothing in ROI",
            LidarRejection::NoCluster => "lidar: no cluster after ground removal",
            LidarRejection::NoSphere => "lidar: no sphere of the known radius",
            LidarRejection::WrongRadius { .. } => "lidar: wrong sphere radius",
            LidarRejection::MultipleSpheres { .. } => "lidar: more than one sphere",
        }
    }
}

impl fmt::Display for LidarRejection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LidarRejection::WrongRadius { free_radius_m, radius_m } => {
                write!(f, "{}: free radius {free_radius_m:.3} m vs {radius_m:.3} m", self.key())
            }
            LidarRejection::MultipleSpheres { count } => write!(f, "{}: {count}", self.key()),
            _ => write!(f, "{}", self.key()),
        }
    }
}

fn median_in_place(v: &mut [f64]) -> f64 {
    v.sort_unstable_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

/// Reduces a static accumulation to one point per ray (median range along the mean
/// direction). Uses the ray ids when every sweep has them, otherwise merges returns whose
/// directions agree within [`LidarConfig::ray_merge_rad`]. Returns the raw finite points
/// instead (and `false`) when rays do not repeat (non-repetitive scan patterns, one sweep).
pub fn per_ray_medians(sweeps: &[Sweep], cfg: &LidarConfig) -> (Vec<Vector3<f64>>, bool) {
    let finite = |p: &Vector3<f64>| p.iter().all(|v| v.is_finite()) && p.norm() > 1e-6;
    let raw: Vec<Vector3<f64>> = sweeps.iter().flat_map(|s| s.points.iter().copied()).filter(finite).collect();
    if sweeps.len() < cfg.min_returns_per_ray {
        return (raw, false);
    }
    let all_ids = sweeps.iter().all(|s| s.ray_ids.as_ref().is_some_and(|r| r.len() == s.points.len()));
    let mut groups: HashMap<u64, (Vector3<f64>, Vec<f64>)> = HashMap::default();
    if all_ids {
        for s in sweeps {
            if let Some(ids) = &s.ray_ids {
                for (p, id) in s.points.iter().zip(ids) {
                    if !finite(p) {
                        continue;
                    }
                    let r = p.norm();
                    let g = groups.entry(*id as u64).or_insert_with(|| (Vector3::zeros(), Vec::new()));
                    g.0 += p / r;
                    g.1.push(r);
                }
            }
        }
    } else {
        // Direction cells of size ray_merge_rad in (azimuth, elevation); returns of one ray
        // fall into the same cell (or a neighbour at a cell edge: those make two half groups,
        // each still a median of its own returns).
        let cell = cfg.ray_merge_rad.max(1e-6);
        for p in &raw {
            let r = p.norm();
            let az = p.y.atan2(p.x);
            let el = (p.z / r).asin();
            let key = (((az / cell).floor() as i64 & 0xffff_ffff) as u64) << 32
                | (((el / cell).floor() as i64) & 0xffff_ffff) as u64;
            let g = groups.entry(key).or_insert_with(|| (Vector3::zeros(), Vec::new()));
            g.0 += p / r;
            g.1.push(r);
        }
    }
    let mut sizes: Vec<usize> = groups.values().map(|g| g.1.len()).collect();
    if sizes.is_empty() {
        return (raw, false);
    }
    sizes.sort_unstable();
    if sizes[sizes.len() / 2] < cfg.min_returns_per_ray {
        return (raw, false);
    }
    let mut keys: Vec<u64> = groups.keys().copied().collect();
    keys.sort_unstable();
    let mut out = Vec::with_capacity(keys.len());
    for k in keys {
        let Some((dsum, ranges)) = groups.get_mut(&k) else {
            continue;
        };
        if ranges.len() < cfg.min_returns_per_ray {
            continue;
        }
        let d = *dsum / dsum.norm();
        let r = median_in_place(ranges);
        out.push(d * r);
    }
    (out, true)
}

type Key = (i64, i64, i64);

fn key_of(p: &Vector3<f64>, cell: f64) -> Key {
    ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64, (p.z / cell).floor() as i64)
}

/// Hash grid over points for radius queries.
struct Grid {
    cell: f64,
    map: HashMap<Key, Vec<usize>>,
}

impl Grid {
    fn new(points: &[Vector3<f64>], cell: f64) -> Self {
        let mut map: HashMap<Key, Vec<usize>> = HashMap::default();
        for (i, p) in points.iter().enumerate() {
            map.entry(key_of(p, cell)).or_default().push(i);
        }
        Self { cell, map }
    }

    /// Indices of the points in the 27 cells around cell `k`, in the order [`Grid::within`]
    /// visits them at a radius of one cell.
    fn around(&self, k: Key, out: &mut Vec<usize>) {
        out.clear();
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(v) = self.map.get(&(k.0 + dx, k.1 + dy, k.2 + dz)) {
                        out.extend_from_slice(v);
                    }
                }
            }
        }
    }

    /// Indices of points within `radius` of `c` (radius <= reach * cell).
    fn within(&self, points: &[Vector3<f64>], c: &Vector3<f64>, radius: f64, out: &mut Vec<usize>) {
        out.clear();
        let reach = (radius / self.cell).ceil() as i64;
        let k = key_of(c, self.cell);
        let r2 = radius * radius;
        for dx in -reach..=reach {
            for dy in -reach..=reach {
                for dz in -reach..=reach {
                    if let Some(v) = self.map.get(&(k.0 + dx, k.1 + dy, k.2 + dz)) {
                        out.extend(v.iter().copied().filter(|&i| (points[i] - c).norm_squared() <= r2));
                    }
                }
            }
        }
    }
}

/// Voxel grid: centroids, and for each voxel the indices of its points.
fn voxelise(points: &[Vector3<f64>], voxel: f64) -> (Vec<Vector3<f64>>, Vec<Vec<usize>>) {
    let mut map: HashMap<Key, usize> = HashMap::default();
    let mut cents: Vec<Vector3<f64>> = Vec::new();
    let mut members: Vec<Vec<usize>> = Vec::new();
    for (i, p) in points.iter().enumerate() {
        let k = key_of(p, voxel);
        let idx = *map.entry(k).or_insert_with(|| {
            cents.push(Vector3::zeros());
            members.push(Vec::new());
            cents.len() - 1
        });
        cents[idx] += p;
        members[idx].push(i);
    }
    for (c, m) in cents.iter_mut().zip(&members) {
        *c /= m.len() as f64;
    }
    (cents, members)
}

/// Statistical outlier removal: keep flags.
fn sor(points: &[Vector3<f64>], k: usize, ratio: f64, voxel: f64) -> Vec<bool> {
    if k == 0 || points.len() <= k {
        return vec![true; points.len()];
    }
    // Cell of a few voxels: one 27-cell lookup per query, a second at twice the radius for
    // sparse (far) points; points without k neighbours there are kept (not judged).
    let cell = (4.0 * voxel).max(0.15);
    let grid = Grid::new(points, cell);
    let mut cand = Vec::new();
    let mut buf = Vec::new();
    let mut d: Vec<f64> = Vec::new();
    let mut mean_d = vec![f64::INFINITY; points.len()];
    let r2 = cell * cell;
    // Cell by cell: the 27 neighbouring cells are looked up once for all points of a cell
    // (the same points, in the same order, as a radius query of one cell per point).
    for (key, members) in &grid.map {
        grid.around(*key, &mut cand);
        for &i in members {
            let p = points[i];
            buf.clear();
            buf.extend(cand.iter().copied().filter(|&j| (points[j] - p).norm_squared() <= r2));
            if buf.len() <= k {
                grid.within(points, &p, 2.0 * cell, &mut buf);
            }
            d.clear();
            d.extend(buf.iter().filter(|&&j| j != i).map(|&j| (points[j] - p).norm()));
            if d.len() < k {
                continue;
            }
            d.select_nth_unstable_by(k - 1, |a, b| a.total_cmp(b));
            mean_d[i] = d[..k].iter().sum::<f64>() / k as f64;
        }
    }
    let fin: Vec<f64> = mean_d.iter().copied().filter(|v| v.is_finite()).collect();
    if fin.is_empty() {
        return vec![true; points.len()];
    }
    let m = fin.iter().sum::<f64>() / fin.len() as f64;
    let sd = (fin.iter().map(|v| (v - m).powi(2)).sum::<f64>() / fin.len() as f64).sqrt();
    let thr = m + ratio * sd;
    mean_d.iter().map(|&v| !v.is_finite() || v <= thr).collect()
}

/// RANSAC ground plane (normal within the tilt limit of z); returns keep flags.
fn remove_ground<R: Rng + ?Sized>(points: &[Vector3<f64>], cfg: &LidarConfig, rng: &mut R) -> Vec<bool> {
    let n = points.len();
    if n < 3 {
        return vec![true; n];
    }
    let cos_tilt = cfg.ground_max_tilt_deg.to_radians().cos();
    let mut best: Option<(usize, Vector3<f64>, f64)> = None;
    for _ in 0..300 {
        let a = points[rng.random_range(0..n)];
        let b = points[rng.random_range(0..n)];
        let c = points[rng.random_range(0..n)];
        let nrm = (b - a).cross(&(c - a));
        let len = nrm.norm();
        if len < 1e-9 {
            continue;
        }
        let nrm = nrm / len;
        if nrm.z.abs() < cos_tilt {
            continue;
        }
        let d = -nrm.dot(&a);
        let count = points.iter().filter(|p| (nrm.dot(p) + d).abs() < cfg.ground_distance_m).count();
        if best.as_ref().is_none_or(|(bc, _, _)| count > *bc) {
            best = Some((count, nrm, d));
        }
    }
    match best {
        Some((count, nrm, d)) if count as f64 >= cfg.ground_min_fraction * n as f64 => {
            points.iter().map(|p| (nrm.dot(p) + d).abs() >= cfg.ground_distance_m).collect()
        }
        _ => vec![true; n],
    }
}

/// Euclidean clustering (union-find over a hash grid); clusters as index lists, sorted by
/// their first index.
fn clusters(points: &[Vector3<f64>], tol: f64) -> Vec<Vec<usize>> {
    let n = points.len();
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    let grid = Grid::new(points, tol);
    let mut cand = Vec::new();
    let t2 = tol * tol;
    // Cell by cell (one 27-cell lookup per cell); each pair is linked from its lower index.
    for (key, members) in &grid.map {
        grid.around(*key, &mut cand);
        for &i in members {
            for &j in &cand {
                if j <= i || (points[j] - points[i]).norm_squared() > t2 {
                    continue;
                }
                let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                if a != b {
                    parent[a.max(b)] = a.min(b);
                }
            }
        }
    }
    let mut groups: HashMap<usize, Vec<usize>> = HashMap::default();
    for i in 0..n {
        let r = find(&mut parent, i);
        groups.entry(r).or_default().push(i);
    }
    let mut out: Vec<Vec<usize>> = groups.into_values().collect();
    out.sort_unstable_by_key(|g| g[0]);
    out
}

/// Centre of the sphere of radius `r` through three points, on the far side from the sensor
/// (the visible cap faces the origin). `None` when the points' circumradius exceeds `r`.
pub fn sphere_from_three_points(a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>, r: f64) -> Option<Vector3<f64>> {
    let ab = b - a;
    let ac = c - a;
    let n = ab.cross(&ac);
    let n2 = n.norm_squared();
    if n2 < 1e-18 {
        return None;
    }
    // Circumcentre of the triangle.
    let cc = a + (n.cross(&ab) * ac.norm_squared() + ac.cross(&n) * ab.norm_squared()) / (2.0 * n2);
    let rho2 = (cc - a).norm_squared();
    if rho2 >= r * r {
        return None;
    }
    let h = (r * r - rho2).sqrt();
    let nu = n / n2.sqrt();
    let c1 = cc + nu * h;
    let c2 = cc - nu * h;
    Some(if c1.norm() > c2.norm() { c1 } else { c2 })
}

struct KnownRadius<'a> {
    points: &'a [Vector3<f64>],
    radius: f64,
    sigma: f64,
}

impl LeastSquaresProblem for KnownRadius<'_> {
    type Params = Vector3<f64>;
    fn num_params(&self) -> usize {
        3
    }
    fn residuals(&self, c: &Vector3<f64>) -> DVector<f64> {
        DVector::from_iterator(
            self.points.len(),
            self.points.iter().map(|p| ((p - c).norm() - self.radius) / self.sigma),
        )
    }
    fn jacobian(&self, c: &Vector3<f64>) -> Option<DMatrix<f64>> {
        let mut j = DMatrix::zeros(self.points.len(), 3);
        for (i, p) in self.points.iter().enumerate() {
            let d = p - c;
            let n = d.norm().max(1e-12);
            for k in 0..3 {
                j[(i, k)] = -d[k] / n / self.sigma;
            }
        }
        Some(j)
    }
    fn retract(&self, c: &Vector3<f64>, d: &DVector<f64>) -> Vector3<f64> {
        c + Vector3::new(d[0], d[1], d[2])
    }
}

struct FreeRadius<'a> {
    points: &'a [Vector3<f64>],
}

impl LeastSquaresProblem for FreeRadius<'_> {
    type Params = Vector4<f64>;
    fn num_params(&self) -> usize {
        4
    }
    fn residuals(&self, x: &Vector4<f64>) -> DVector<f64> {
        let c = Vector3::new(x[0], x[1], x[2]);
        DVector::from_iterator(self.points.len(), self.points.iter().map(|p| (p - c).norm() - x[3]))
    }
    fn retract(&self, x: &Vector4<f64>, d: &DVector<f64>) -> Vector4<f64> {
        x + Vector4::new(d[0], d[1], d[2], d[3])
    }
}

/// Centre, covariance, RMS (m) and inlier points of a refinement.
type Refined = (Vector3<f64>, Matrix3<f64>, f64, Vec<Vector3<f64>>);

/// Robust known-radius refinement: Huber IRLS with a MAD scale, then incidence gating.
/// Returns centre, covariance, RMS and the inlier points.
fn refine_known_radius(pts: &[Vector3<f64>], init: Vector3<f64>, cfg: &LidarConfig) -> Option<Refined> {
    let r = cfg.radius_m;
    let mut c = init;
    let mut sel: Vec<Vector3<f64>> =
        pts.iter().filter(|p| ((*p - c).norm() - r).abs() < cfg.inlier_m).copied().collect();
    let mut cov = Matrix3::identity() * f64::INFINITY;
    let mut rms = f64::INFINITY;
    let max_inc = cfg.max_incidence_deg.to_radians().cos();
    for round in 0..3 {
        if sel.len() < 4 {
            return None;
        }
        let res: Vec<f64> = sel.iter().map(|p| (p - c).norm() - r).collect();
        let sigma = (stats::mad(&res).unwrap_or(cfg.inlier_m) * stats::MAD_TO_SIGMA).max(5e-4);
        let prob = KnownRadius { points: &sel, radius: r, sigma };
        let lmcfg = LmConfig {
            loss: RobustLoss::Huber { k: calib_core::robust::HUBER_95 },
            max_iterations: 50,
            ..LmConfig::default()
        };
        let rep = lm::solve(&prob, c, &lmcfg).ok()?;
        c = rep.params;
        if let Some(cv) = rep.covariance {
            cov = Matrix3::from_iterator(cv.iter().copied());
        }
        let gate = (3.0 * sigma).max(2e-3).min(cfg.inlier_m);
        let next: Vec<Vector3<f64>> = pts
            .iter()
            .filter(|p| {
                let d = *p - c;
                let ok = (d.norm() - r).abs() < if round == 0 { cfg.inlier_m } else { gate };
                // Incidence: angle between the surface normal and the reversed ray.
                let cos_inc = -(d / d.norm()).dot(&(*p / p.norm()));
                ok && cos_inc > max_inc
            })
            .copied()
            .collect();
        let rr: Vec<f64> = sel.iter().map(|p| (p - c).norm() - r).collect();
        rms = stats::rms(&rr).unwrap_or(f64::INFINITY);
        sel = next;
    }
    Some((c, cov, rms, sel))
}

/// Known-radius centre of the raw points of `sweeps` near a detected sphere `center` (within
/// the RANSAC inlier distance of its surface), refined from `center`. Used to compare parts
/// of an accumulation (is the ball still?); `None` with too few points.
pub fn refit_center(sweeps: &[Sweep], center: &Vector3<f64>, cfg: &LidarConfig) -> Option<Vector3<f64>> {
    let r = cfg.radius_m;
    let near: Vec<Vector3<f64>> = sweeps
        .iter()
        .flat_map(|s| s.points.iter())
        .filter(|p| p.iter().all(|v| v.is_finite()) && ((*p - center).norm() - r).abs() < 2.0 * cfg.inlier_m)
        .copied()
        .collect();
    if near.len() < cfg.min_inliers {
        return None;
    }
    refine_known_radius(&near, *center, cfg).map(|(c, ..)| c)
}

/// A sphere candidate wins over the others when it has this many times their inliers.
const DOMINANCE_RATIO: f64 = 2.0;

/// Detects exactly one sphere of the known radius in a static accumulation of sweeps.
pub fn detect_lidar_sphere<R: Rng + ?Sized>(
    sweeps: &[Sweep],
    cfg: &LidarConfig,
    rng: &mut R,
) -> Result<LidarDetection, LidarRejection> {
    let (pts, medians) = per_ray_medians(sweeps, cfg);
    if pts.is_empty() {
        return Err(LidarRejection::EmptyCloud);
    }
    let roi: Vec<Vector3<f64>> = pts
        .into_iter()
        .filter(|p| {
            let r = p.norm();
            r >= cfg.roi_min_range_m && r <= cfg.roi_max_range_m && cfg.roi_min_x_m.is_none_or(|x| p.x > x)
        })
        .collect();
    if roi.is_empty() {
        return Err(LidarRejection::EmptyRoi);
    }
    let (cents, members) = voxelise(&roi, cfg.voxel_m);
    let keep_sor = sor(&cents, cfg.sor_neighbours, cfg.sor_std_ratio, cfg.voxel_m);
    let idx1: Vec<usize> = (0..cents.len()).filter(|&i| keep_sor[i]).collect();
    let c1: Vec<Vector3<f64>> = idx1.iter().map(|&i| cents[i]).collect();
    let keep_g = remove_ground(&c1, cfg, rng);
    let idx2: Vec<usize> = (0..c1.len()).filter(|&i| keep_g[i]).map(|i| idx1[i]).collect();
    let c2: Vec<Vector3<f64>> = idx2.iter().map(|&i| cents[i]).collect();
    let groups: Vec<Vec<usize>> =
        clusters(&c2, cfg.cluster_tolerance_m).into_iter().filter(|g| g.len() >= cfg.min_cluster_voxels).collect();
    if groups.is_empty() {
        return Err(LidarRejection::NoCluster);
    }
    let r = cfg.radius_m;
    let mut found: Vec<LidarDetection> = Vec::new();
    let mut wrong_radius = None;
    for g in groups {
        let cpts: Vec<Vector3<f64>> = g.iter().flat_map(|&k| members[idx2[k]].iter().map(|&i| roi[i])).collect();
        if cpts.len() < cfg.min_inliers {
            continue;
        }
        let grid = Grid::new(&cpts, 2.0 * r);
        // Both RANSAC queries (radius 2r and r + inlier <= 2r, grid cell 2r) scan the 27 cells
        // around one cell: those candidate lists are gathered once per cell.
        let mut around: HashMap<Key, Vec<usize>> = HashMap::default();
        let mut query = |c: &Vector3<f64>, radius: f64, out: &mut Vec<usize>| {
            let cand = around.entry(key_of(c, grid.cell)).or_insert_with_key(|k| {
                let mut v = Vec::new();
                grid.around(*k, &mut v);
                v
            });
            let r2 = radius * radius;
            out.clear();
            out.extend(cand.iter().copied().filter(|&i| (cpts[i] - c).norm_squared() <= r2));
        };
        let mut near = Vec::new();
        let mut best: Option<(usize, Vector3<f64>)> = None;
        // No adaptive stopping here: the refinement keeps the RANSAC inlier set, and a cluster
        // often holds the ball and its support, two structures of similar inlier fraction.
        for _ in 0..cfg.ransac_iterations {
            let a = cpts[rng.random_range(0..cpts.len())];
            query(&a, 2.0 * r, &mut near);
            if near.len() < 3 {
                continue;
            }
            let b = cpts[near[rng.random_range(0..near.len())]];
            let c = cpts[near[rng.random_range(0..near.len())]];
            let Some(center) = sphere_from_three_points(&a, &b, &c, r) else {
                continue;
            };
            query(&center, r + cfg.inlier_m, &mut near);
            let count = near.iter().filter(|&&i| ((cpts[i] - center).norm() - r).abs() < cfg.inlier_m).count();
            if best.as_ref().is_none_or(|(bc, _)| count > *bc) {
                best = Some((count, center));
            }
        }
        let Some((count, center0)) = best else {
            continue;
        };
        if count < cfg.min_inliers {
            continue;
        }
        let Some((center, cov, rms, inl)) = refine_known_radius(&cpts, center0, cfg) else {
            continue;
        };
        if inl.len() < cfg.min_inliers {
            continue;
        }
        // Purity: points near the sphere that are not on its surface (a bigger or smaller
        // ball, a bush) make the candidate fail.
        grid.within(&cpts, &center, r + 2.0 * cfg.inlier_m, &mut near);
        let on = near.iter().filter(|&&i| ((cpts[i] - center).norm() - r).abs() < cfg.inlier_m).count();
        if (on as f64) < cfg.min_purity * near.len() as f64 {
            continue;
        }
        // Centre behind the visible cap.
        let mean_range = inl.iter().map(|p| p.norm()).sum::<f64>() / inl.len() as f64;
        if center.norm() <= mean_range {
            continue;
        }
        let free = lm::solve(
            &FreeRadius { points: &inl },
            Vector4::new(center.x, center.y, center.z, r),
            &LmConfig::default(),
        )
        .ok();
        let (free_r, free_std) = match &free {
            Some(rep) => {
                (rep.params[3], rep.covariance.as_ref().map(|c| c[(3, 3)].max(0.0).sqrt()).unwrap_or(f64::INFINITY))
            }
            None => (f64::NAN, f64::INFINITY),
        };
        if !((free_r - r).abs() < cfg.free_radius_tol_m.max(4.0 * free_std.min(r))) {
            wrong_radius = Some(LidarRejection::WrongRadius { free_radius_m: free_r, radius_m: r });
            continue;
        }
        found.push(LidarDetection {
            center_m: center,
            center_cov: cov,
            free_radius_m: free_r,
            rms_m: rms,
            inliers: inl.len(),
            per_ray_medians: medians,
            roi_points: roi.len(),
        });
    }
    // The same ball split into two clusters counts once.
    let mut distinct: Vec<LidarDetection> = Vec::new();
    for d in found {
        if let Some(e) = distinct.iter_mut().find(|e| (e.center_m - d.center_m).norm() < r) {
            if d.inliers > e.inliers {
                *e = d;
            }
        } else {
            distinct.push(d);
        }
    }
    // Several candidates: accept the best only if it clearly dominates (a ball next to
    // curved clutter); two comparable spheres are ambiguous.
    distinct.sort_by_key(|d| std::cmp::Reverse(d.inliers));
    match distinct.len() {
        0 => Err(wrong_radius.unwrap_or(LidarRejection::NoSphere)),
        1 => Ok(distinct.remove(0)),
        _ if distinct[1].inliers as f64 * DOMINANCE_RATIO <= distinct[0].inliers as f64 => Ok(distinct.remove(0)),
        n => Err(LidarRejection::MultipleSpheres { count: n }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn three_point_sphere_is_exact() {
        let c = Vector3::new(2.0, 0.3, -0.1);
        let r = 0.1;
        let p = |az: f64, el: f64| c + Vector3::new(-(el.cos() * az.cos()), el.cos() * az.sin(), el.sin()) * r;
        let s = sphere_from_three_points(&p(0.1, 0.2), &p(-0.5, 0.1), &p(0.3, -0.6), r).unwrap();
        assert!((s - c).norm() < 1e-12, "{s}");
    }

    #[test]
    fn medians_by_ray_id() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let d = Vector3::new(1.0, 0.0, 0.0);
        let sweeps: Vec<Sweep> = (0..41)
            .map(|_| Sweep { points: vec![d * (2.0 + rng.random_range(-0.01..0.01))], ray_ids: Some(vec![7]) })
            .collect();
        let (pts, med) = per_ray_medians(&sweeps, &LidarConfig::default());
        assert!(med);
        assert_eq!(pts.len(), 1);
        // Median of 41 uniform(-1, 1) cm samples: std ~ 0.25 cm.
        assert!((pts[0].x - 2.0).abs() < 0.01);
    }

    #[test]
    fn empty_and_nan_clouds_are_rejected() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let cfg = LidarConfig::default();
        assert_eq!(detect_lidar_sphere(&[], &cfg, &mut rng), Err(LidarRejection::EmptyCloud));
        let nan = Sweep { points: vec![Vector3::new(f64::NAN, 0.0, 0.0); 10], ray_ids: None };
        assert_eq!(detect_lidar_sphere(&[nan], &cfg, &mut rng), Err(LidarRejection::EmptyCloud));
    }
}
