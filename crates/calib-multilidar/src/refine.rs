//! Sensor-level point-to-plane refinement: the relative (sensor-to-sensor) errors are refined
//! directly against a surface model of all views, with every view of a sensor moving rigidly
//! with that sensor's extrinsic. Fewer unknowns (6 per sensor instead of 6 per view) than the
//! per-view registration, so sensors that share few surfaces are still held together by the
//! whole trajectory. The reference sensor is held (it carries the common error, which the
//! two-stage solve estimates with the observability analysis).
//!
//! View `j` of sensor `s` with vehicle pose `T_e,j` and world points `p` (built with the current
//! extrinsic) moves to `T_e,j C_s T_e,j^-1 p`; residual `n_k . (that - x_k)` against the best
//! surfel `k`, Huber loss, Gauss-Newton on the left perturbation of `C_s` (vehicle frame).

use crate::mathx::{Grid, iso_from_vec};
use crate::registration::{PLANE_GATE_SIGMAS, RegistrationConfig, Surfel, build_surfels};
use nalgebra::{DMatrix, DVector, Isometry3, Matrix6, Vector3, Vector6};

/// One view for the refinement.
#[derive(Debug, Clone)]
pub(crate) struct SensorView {
    pub(crate) sensor: usize,
    pub(crate) world_from_vehicle: Isometry3<f64>,
    pub(crate) world_pts: Vec<Vector3<f64>>,
    /// Ground points near the target (world), residuals against the common ground plane.
    pub(crate) ground_pts: Vec<Vector3<f64>>,
}

/// Fewest ground points of a view for its ground residuals.
pub(crate) const MIN_GROUND_POINTS: usize = 20;

/// A ground plane `n . p = d` (world) with the std of its points about it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct GroundPlane {
    pub(crate) n: Vector3<f64>,
    pub(crate) d: f64,
    pub(crate) sigma: f64,
}

impl GroundPlane {
    /// Signed height of `p` above the plane (m).
    pub(crate) fn height(&self, p: &Vector3<f64>) -> f64 {
        self.n.dot(p) - self.d
    }
}

/// Point-to-plane gate of the first iteration (m), shrinking by `GATE_SHRINK` per iteration
/// down to the registration's own gate.
const INITIAL_GATE_M: f64 = 0.6;
/// Per-iteration shrink factor of the gate.
const GATE_SHRINK: f64 = 0.7;
/// Damping relative to the mean Hessian diagonal.
const DAMPING: f64 = 1e-4;

/// Returns the correction `C_s` per sensor (identity for the reference and absent sensors): the
/// refined extrinsic is `C_s * vehicle_from_lidar_s`; and per sensor the covariance of `C_s`
/// (left perturbation `[t, rotation vector]`, vehicle frame; `None` for the reference, absent
/// sensors and sensors with fewer than [`MIN_COVARIANCE_VIEWS`] views).
///
/// The covariance is the cluster-robust ("sandwich") one with the views as clusters,
/// `H^-1 (sum_j g_j g_j^T + lag-1 terms) H^-1` for the Gauss-Newton matrix `H` of the sensor and
/// the gradient `g_j` of its view `j` at the solution, with Bartlett weight 1/2 on consecutive
/// views and the small-sample factor `M / (M - 1)`. The points of one view share its pose error
/// and the surface-model errors where it looks, so the point-count covariance `sigma^2 H^-1`
/// is far too small (0.05 degree reported where seeds missed by 0.2); the scatter of the views'
/// pulls is what the data say about the sensor's pose.
pub(crate) fn refine_relative(
    views: &[SensorView],
    n_sensors: usize,
    reference: usize,
    cfg: &RegistrationConfig,
    iterations: usize,
) -> (Vec<Isometry3<f64>>, Vec<Option<Matrix6<f64>>>) {
    let mut corr = vec![Isometry3::identity(); n_sensors];
    let mut covs = vec![None; n_sensors];
    let mut done = false;
    let st2 = cfg.centre_spacing_m.powi(2);
    // Ground residuals only from views whose ground is a patch, not a strip: a narrow strip at
    // one range ties the sensor's height to its tilt about the strip (both move the strip
    // alike) and, weighted by its many points, overrides the target's tilt information with the
    // strip's small biases (a left sensor with a 0.3-0.5 m strip was pulled 0.8 degree off).
    // A sensor with only a few such views keeps none: one view's ground would set its tilt.
    let mut wide_ground: Vec<bool> = views
        .iter()
        .map(|v| v.ground_pts.len() >= MIN_GROUND_POINTS && minor_extent_m(&v.ground_pts) >= MIN_GROUND_WIDTH_M)
        .collect();
    let mut wide_per_sensor = vec![0usize; n_sensors];
    for (v, w) in views.iter().zip(&wide_ground) {
        if *w && v.sensor < n_sensors {
            wide_per_sensor[v.sensor] += 1;
        }
    }
    for (v, w) in views.iter().zip(wide_ground.iter_mut()) {
        if wide_per_sensor.get(v.sensor).copied().unwrap_or(0) < MIN_WIDE_GROUND_VIEWS {
            *w = false;
        }
    }
    for it in 0..=iterations {
        let eval_only = done || it == iterations;
        // Wide gate first so a sensor still off by decimetres is pulled in, then the fine one.
        let gate_floor = INITIAL_GATE_M * GATE_SHRINK.powi(it.min(iterations.saturating_sub(1)) as i32);
        let huber = cfg.huber_m.max(gate_floor / PLANE_GATE_SIGMAS);
        let moved: Vec<Vec<Vector3<f64>>> = views
            .iter()
            .map(|v| {
                let t = v.world_from_vehicle * corr[v.sensor] * v.world_from_vehicle.inverse();
                v.world_pts.iter().map(|p| t.transform_point(&(*p).into()).coords).collect()
            })
            .collect();
        let moved_ground: Vec<Vec<Vector3<f64>>> = views
            .iter()
            .map(|v| {
                let t = v.world_from_vehicle * corr[v.sensor] * v.world_from_vehicle.inverse();
                v.ground_pts.iter().map(|p| t.transform_point(&(*p).into()).coords).collect()
            })
            .collect();
        // The reference sensor's ground near the target is the plane the other sensors' ground
        // must lie on (slope from all sensors' ground, height from the reference's, which is held).
        let plane = joint_ground(views, &moved_ground, n_sensors, reference, cfg.sigma_floor_m).map(|(p, _)| p);
        // Each sensor registers against a surface model of the OTHER sensors' views only: its
        // own points would pin it where it is (they move with it), and this refinement is about
        // the sensor-to-sensor transforms.
        let models: Vec<Option<(Vec<Surfel>, Grid)>> = (0..n_sensors)
            .map(|s| {
                if s == reference {
                    return None;
                }
                let union: Vec<Vector3<f64>> = views
                    .iter()
                    .zip(&moved)
                    .filter(|(v, _)| v.sensor != s)
                    .flat_map(|(_, m)| m.iter().copied())
                    .collect();
                let surfels = build_surfels(&union, cfg.centre_spacing_m, cfg);
                if surfels.is_empty() {
                    return None;
                }
                let sx: Vec<Vector3<f64>> = surfels.iter().map(|s| s.x).collect();
                let grid = Grid::new(&sx, cfg.centre_spacing_m.max(0.5 * gate_floor));
                Some((surfels, grid))
            })
            .collect();
        if models.iter().all(Option::is_none) && plane.is_none() {
            break;
        }
        let mut h = vec![Matrix6::<f64>::zeros(); n_sensors];
        let mut g = vec![Vector6::<f64>::zeros(); n_sensors];
        let mut gv = vec![Vector6::<f64>::zeros(); views.len()];
        for (vi, ((v, pts), gpts)) in views.iter().zip(&moved).zip(&moved_ground).enumerate() {
            if v.sensor == reference {
                continue;
            }
            let g_before = g[v.sensor];
            let rinv = v.world_from_vehicle.rotation.inverse();
            if let Some(pl) = plane.filter(|_| wide_ground[vi]) {
                let nv = rinv * pl.n;
                for q in gpts {
                    let r = pl.height(q);
                    if r.abs() > PLANE_GATE_SIGMAS * pl.sigma.max(huber) {
                        continue;
                    }
                    let hub = if r.abs() <= huber { 1.0 } else { huber / r.abs() };
                    let w = hub / (pl.sigma * pl.sigma);
                    let u = v.world_from_vehicle.inverse_transform_point(&(*q).into()).coords;
                    let jr = u.cross(&nv);
                    let j = Vector6::new(nv.x, nv.y, nv.z, jr.x, jr.y, jr.z);
                    h[v.sensor] += w * j * j.transpose();
                    g[v.sensor] += w * r * j;
                }
            }
            let Some((surfels, grid)) = &models[v.sensor] else { continue };
            for q in pts {
                let mut best: Option<(f64, usize)> = None;
                grid.for_each_near(q, |k| {
                    let s = &surfels[k];
                    let d = q - s.x;
                    let dn = s.n.dot(&d);
                    let m = dn * dn / (s.sigma_n * s.sigma_n) + (d.norm_squared() - dn * dn) / st2;
                    if best.is_none_or(|(bm, _)| m < bm) {
                        best = Some((m, k));
                    }
                });
                let Some((_, k)) = best else { continue };
                let s = &surfels[k];
                let r = s.n.dot(&(q - s.x));
                if r.abs() > PLANE_GATE_SIGMAS * s.sigma_n.max(huber) {
                    continue;
                }
                let hub = if r.abs() <= huber { 1.0 } else { huber / r.abs() };
                let w = hub / (s.sigma_n * s.sigma_n);
                // Vehicle-frame point and normal.
                let u = v.world_from_vehicle.inverse_transform_point(&(*q).into()).coords;
                let nv = rinv * s.n;
                let jr = u.cross(&nv);
                let j = Vector6::new(nv.x, nv.y, nv.z, jr.x, jr.y, jr.z);
                h[v.sensor] += w * j * j.transpose();
                g[v.sensor] += w * r * j;
            }
            gv[vi] = g[v.sensor] - g_before;
        }
        if eval_only {
            for (s, c) in covs.iter_mut().enumerate() {
                if s != reference {
                    *c = sandwich(views, &gv, s, &h[s]);
                }
            }
            break;
        }
        let mut step_norm: f64 = 0.0;
        for s in 0..n_sensors {
            if s == reference || h[s].trace() <= 0.0 {
                continue;
            }
            let damp = DAMPING * h[s].trace() / 6.0;
            let Some(ch) = (h[s] + Matrix6::identity() * damp).cholesky() else { continue };
            let dx = ch.solve(&(-g[s]));
            step_norm = step_norm.max(dx.norm());
            corr[s] = iso_from_vec(&dx) * corr[s];
        }
        if step_norm < 1e-7 {
            done = true;
        }
    }
    (corr, covs)
}

/// Fewest views of a sensor for its sandwich covariance.
pub(crate) const MIN_COVARIANCE_VIEWS: usize = 3;

/// Cluster-robust covariance of sensor `s` from its views' gradients `gv` (views in time order
/// within a sensor) and its Gauss-Newton matrix `h` (see [`refine_relative`]).
fn sandwich(views: &[SensorView], gv: &[Vector6<f64>], s: usize, h: &Matrix6<f64>) -> Option<Matrix6<f64>> {
    let idx: Vec<usize> = (0..views.len()).filter(|&j| views[j].sensor == s).collect();
    let m = idx.len();
    if m < MIN_COVARIANCE_VIEWS || h.trace() <= 0.0 {
        return None;
    }
    let mut meat = Matrix6::<f64>::zeros();
    for (k, &j) in idx.iter().enumerate() {
        meat += gv[j] * gv[j].transpose();
        if let Some(&j2) = idx.get(k + 1) {
            let c = gv[j] * gv[j2].transpose();
            meat += 0.5 * (c + c.transpose());
        }
    }
    meat *= m as f64 / (m - 1) as f64;
    let damp = DAMPING * h.trace() / 6.0;
    let hi = (h + Matrix6::identity() * damp).try_inverse()?;
    let c = hi * meat * hi;
    Some((c + c.transpose()) * 0.5)
}

/// Smallest standard deviation across a view's ground points (m) for its ground residuals in
/// the refinement: that of a 1 m wide strip.
const MIN_GROUND_WIDTH_M: f64 = 0.29;

/// Fewest views with a wide ground patch for a sensor's ground residuals in the refinement.
const MIN_WIDE_GROUND_VIEWS: usize = 5;

/// Standard deviation of `pts` along their middle principal axis (m): the width of a strip.
fn minor_extent_m(pts: &[Vector3<f64>]) -> f64 {
    crate::mathx::local_plane(pts).map_or(0.0, |(_, _, ev)| ev[1].max(0.0).sqrt())
}

/// A sensor's ground height above the reference's (m) and its number of ground points.
pub(crate) type GroundOffset = Option<(f64, usize)>;

/// Most ground points used by the joint ground fit (evenly strided).
const MAX_GROUND_FIT_POINTS: usize = 20_000;

/// Joint fit of the ground near the target: one slope common to all sensors and one height
/// per sensor, `z = a (x - x0) + b (y - y0) + c_s`, least squares with two rounds of 3-sigma
/// outlier rejection. Sensors see different strips of ground beside the target; a plane fitted
/// to one sensor's strip and extrapolated to another's would be tilted by that strip's noise,
/// while every strip at its own orientation adds to the common slope here. Returns the
/// reference's plane (std of all points about their sensor's plane, at least `floor`) and per
/// sensor `(c_s - c_ref, points)` (`None` without ground). `grounds[j]` belongs to `views[j]`.
fn joint_ground(
    views: &[SensorView],
    grounds: &[Vec<Vector3<f64>>],
    n_sensors: usize,
    reference: usize,
    floor: f64,
) -> Option<(GroundPlane, Vec<GroundOffset>)> {
    let sensors: Vec<usize> = views.iter().map(|v| v.sensor).collect();
    joint_ground_by(&sensors, grounds, n_sensors, reference, floor)
}

/// Views with ground of each sensor (at least [`MIN_GROUND_POINTS`] points).
fn ground_views_per_sensor(sensors: &[usize], grounds: &[Vec<Vector3<f64>>], n_sensors: usize) -> Vec<usize> {
    let mut c = vec![0usize; n_sensors];
    for (s, g) in sensors.iter().zip(grounds) {
        if g.len() >= MIN_GROUND_POINTS && *s < n_sensors {
            c[*s] += 1;
        }
    }
    c
}

/// [`joint_ground`] with the sensor of each ground given directly. A sensor with ground in
/// fewer than [`MIN_GROUND_VIEWS`] views takes no part: one or two views of ground would set its
/// height (and through it its tilt) from one place.
fn joint_ground_by(
    sensors: &[usize],
    grounds: &[Vec<Vector3<f64>>],
    n_sensors: usize,
    reference: usize,
    floor: f64,
) -> Option<(GroundPlane, Vec<GroundOffset>)> {
    let per = ground_views_per_sensor(sensors, grounds, n_sensors);
    let usable = |s: usize, g: &Vec<Vector3<f64>>| g.len() >= MIN_GROUND_POINTS && per[s] >= MIN_GROUND_VIEWS;
    let total: usize = sensors.iter().zip(grounds).filter(|(s, g)| usable(**s, g)).map(|(_, g)| g.len()).sum();
    let stride = total.div_ceil(MAX_GROUND_FIT_POINTS).max(1);
    let mut pts: Vec<(usize, Vector3<f64>)> = Vec::new();
    for (s, g) in sensors.iter().zip(grounds) {
        if usable(*s, g) {
            pts.extend(g.iter().step_by(stride).map(|p| (*s, *p)));
        }
    }
    if pts.is_empty() {
        return None;
    }
    let mut count = vec![0usize; n_sensors];
    for (s, _) in &pts {
        count[*s] += 1;
    }
    if count.get(reference).copied().unwrap_or(0) < MIN_GROUND_POINTS {
        return None;
    }
    let c0 = pts.iter().map(|(_, p)| p).sum::<Vector3<f64>>() / pts.len() as f64;
    let dim = 2 + n_sensors;
    let mut keep = vec![true; pts.len()];
    let mut sol = DVector::zeros(dim);
    let mut sigma = floor;
    for round in 0..3 {
        let mut a = DMatrix::<f64>::zeros(dim, dim);
        let mut b = DVector::<f64>::zeros(dim);
        for ((s, p), k) in pts.iter().zip(&keep) {
            if !k {
                continue;
            }
            let mut row = DVector::zeros(dim);
            row[0] = p.x - c0.x;
            row[1] = p.y - c0.y;
            row[2 + s] = 1.0;
            a += &row * row.transpose();
            b += &row * p.z;
        }
        for s in 0..n_sensors {
            if a[(2 + s, 2 + s)] == 0.0 {
                a[(2 + s, 2 + s)] = 1.0;
            }
        }
        sol = a.cholesky()?.solve(&b);
        let res: Vec<f64> =
            pts.iter().map(|(s, p)| (p.z - sol[0] * (p.x - c0.x) - sol[1] * (p.y - c0.y) - sol[2 + s]).abs()).collect();
        let kept: Vec<f64> = res.iter().zip(&keep).filter(|(_, k)| **k).map(|(r, _)| *r).collect();
        sigma = (1.4826 * crate::mathx::median(&kept)).max(floor);
        if round < 2 {
            for (k, r) in keep.iter_mut().zip(&res) {
                *k = *r <= 3.0 * sigma.max(1e-3);
            }
        }
    }
    let n = Vector3::new(-sol[0], -sol[1], 1.0).normalize();
    // Reference plane through (x0, y0, c_ref).
    let on = Vector3::new(c0.x, c0.y, sol[2 + reference]);
    let plane = GroundPlane { n, d: n.dot(&on), sigma };
    let offsets = (0..n_sensors)
        .map(|s| (count[s] >= MIN_GROUND_POINTS).then(|| ((sol[2 + s] - sol[2 + reference]) * n.z, count[s])))
        .collect();
    Some((plane, offsets))
}

/// Per sensor, the height of its ground near the target above the reference sensor's (joint
/// fit, [`joint_ground`]) and the number of ground points (`None`: no ground, or no reference
/// ground; the reference's own entry is 0). With every sensor placed right they agree to the
/// ground roughness; a sensor placed too high by `dz` shows `dz` (the target seen from one side
/// fixes a sensor's height only through its grazing top faces).
pub(crate) fn ground_offsets(views: &[SensorView], n_sensors: usize, reference: usize) -> Vec<GroundOffset> {
    let grounds: Vec<Vec<Vector3<f64>>> = views.iter().map(|v| v.ground_pts.clone()).collect();
    joint_ground(views, &grounds, n_sensors, reference, 0.0).map_or_else(|| vec![None; n_sensors], |(_, o)| o)
}

/// Floor of the standard deviation of a ground-plane normal (rad): ground roughness and the
/// pose errors shared by the points of one sweep are not in the point-count statistics.
const GROUND_NORMAL_FLOOR_RAD: f64 = 0.1 * std::f64::consts::PI / 180.0;

/// A ground tilt of one sensor against the reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct GroundTilt {
    /// Angle between the two planes (rad).
    pub(crate) angle_rad: f64,
    /// The angle in standard deviations of the difference of the two plane normals (the
    /// square root of its 2-dof chi-square).
    pub(crate) sigmas: f64,
}

/// Plane fit of `pts` with the covariance of its unit normal (tangent-plane, 3 x 3 of rank 2):
/// `lambda_0 / N (u1 u1^T / lambda_1 + u2 u2^T / lambda_2)` for the scatter eigenvalues
/// `lambda_0 <= lambda_1 <= lambda_2` and in-plane axes `u1, u2`, plus the floor. A narrow strip
/// of ground (small `lambda_1`) gives a normal that is poorly known across the strip.
fn plane_with_cov(pts: &[Vector3<f64>]) -> Option<(Vector3<f64>, nalgebra::Matrix3<f64>)> {
    if pts.len() < 3 {
        return None;
    }
    let c = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
    let mut m = nalgebra::Matrix3::zeros();
    for p in pts {
        let d = p - c;
        m += d * d.transpose();
    }
    m /= pts.len() as f64;
    let (vals, vecs) = crate::mathx::sym_eigen_sorted(&m);
    let n = vecs.column(0).into_owned();
    let n = if n.z < 0.0 { -n } else { n };
    let f2 = GROUND_NORMAL_FLOOR_RAD.powi(2);
    let mut cov = nalgebra::Matrix3::zeros();
    for k in 1..3 {
        let u = vecs.column(k).into_owned();
        let v = vals[0].max(0.0) / (pts.len() as f64 * vals[k].max(1e-12)) + f2;
        cov += u * u.transpose() * v;
    }
    Some((n, cov))
}

/// Per sensor, the tilt of the least-squares plane of its ground points (all its views)
/// against the reference sensor's (`None` without ground). A flat ground patch seen by sensors
/// placed right gives the same plane within the fit's uncertainty; a sensor whose tilt error
/// is hidden by a height error (both move its view of a distant target the same way) shows the
/// tilt here, if its ground is wide enough to show it.
pub(crate) fn ground_tilts(views: &[SensorView], n_sensors: usize, reference: usize) -> Vec<Option<GroundTilt>> {
    let sensors: Vec<usize> = views.iter().map(|v| v.sensor).collect();
    let grounds: Vec<Vec<Vector3<f64>>> = views.iter().map(|v| v.ground_pts.clone()).collect();
    let per = ground_views_per_sensor(&sensors, &grounds, n_sensors);
    let fit = |s: usize| {
        if per.get(s).copied().unwrap_or(0) < MIN_GROUND_VIEWS {
            return None;
        }
        let pts: Vec<Vector3<f64>> = views
            .iter()
            .filter(|v| v.sensor == s && v.ground_pts.len() >= MIN_GROUND_POINTS)
            .flat_map(|v| v.ground_pts.iter().copied())
            .collect();
        if pts.len() < 2 * MIN_GROUND_POINTS {
            return None;
        }
        plane_with_cov(&pts)
    };
    let Some((nr, cr)) = fit(reference) else { return vec![None; n_sensors] };
    (0..n_sensors)
        .map(|s| {
            let (n, c) = fit(s)?;
            let angle_rad = n.dot(&nr).clamp(-1.0, 1.0).acos();
            // Difference of the normals in the reference's tangent plane, with both covariances.
            let d = n - nr;
            let cov = c + cr;
            let (vals, vecs) = crate::mathx::sym_eigen_sorted(&cov);
            let mut chi2 = 0.0;
            for k in 1..3 {
                let u = vecs.column(k).into_owned();
                chi2 += u.dot(&d).powi(2) / vals[k].max(1e-18);
            }
            Some(GroundTilt { angle_rad, sigmas: chi2.sqrt() })
        })
        .collect()
}

/// Fewest views with ground for a sensor's ground to enter the joint ground fit, the height
/// alignment and the ground checks.
pub(crate) const MIN_GROUND_VIEWS: usize = 3;

/// A view's ground points whose RMS height about their sensor's plane in the joint fit exceeds
/// this (m), and three times the fit's robust sigma, are not ground. True ground seen at 2 cm
/// range noise lies within 0.5 cm of its plane, and a sensor tilted by the 3 degree prior error
/// spreads a 1 m patch by about 1.5 cm RMS; a RANSAC plane that caught the foot of a target face
/// (a small ground patch beside a face, seen by a sensor passing close) spreads its "ground" by
/// 3-9 cm and put a sensor's ground 2-7 cm too high.
const GROUND_VIEW_MAX_RMS_M: f64 = 0.02;

/// Clears the ground of the views whose ground does not lie on the joint ground fit (common
/// slope, one height per sensor), [`GROUND_VIEW_MAX_RMS_M`], two passes; then the ground of
/// sensors left with fewer than [`MIN_GROUND_VIEWS`] views. `sensors[j]` is the sensor of
/// `grounds[j]`. Returns the number of views whose ground was cleared.
pub(crate) fn reject_inconsistent_ground(
    sensors: &[usize],
    grounds: &mut [Vec<Vector3<f64>>],
    n_sensors: usize,
) -> usize {
    let mut cleared = 0;
    for _ in 0..2 {
        // The sensor with the most ground points holds the baseline (heights are relative).
        let mut pts_per = vec![0usize; n_sensors];
        for (s, g) in sensors.iter().zip(grounds.iter()) {
            if *s < n_sensors && g.len() >= MIN_GROUND_POINTS {
                pts_per[*s] += g.len();
            }
        }
        let Some(reference) = (0..n_sensors).max_by_key(|&s| pts_per[s]) else { break };
        let Some((plane, offsets)) = joint_ground_by(sensors, grounds, n_sensors, reference, 0.0) else { break };
        let limit = GROUND_VIEW_MAX_RMS_M.max(3.0 * plane.sigma);
        let mut changed = false;
        for (s, g) in sensors.iter().zip(grounds.iter_mut()) {
            if g.len() < MIN_GROUND_POINTS {
                continue;
            }
            let Some(Some((off, _))) = offsets.get(*s) else { continue };
            let ms = g.iter().map(|p| (plane.height(p) - off).powi(2)).sum::<f64>() / g.len() as f64;
            if ms.sqrt() > limit {
                g.clear();
                cleared += 1;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    let per = ground_views_per_sensor(sensors, grounds, n_sensors);
    for (s, g) in sensors.iter().zip(grounds.iter_mut()) {
        if !g.is_empty() && per.get(*s).copied().unwrap_or(0) < MIN_GROUND_VIEWS {
            g.clear();
            cleared += 1;
        }
    }
    cleared
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// A 1.5 m x 1 m ground patch at height `z0`, tilted by `tilt_rad` about x, with `sd` noise.
    fn patch(rng: &mut ChaCha8Rng, z0: f64, tilt_rad: f64, sd: f64) -> Vec<Vector3<f64>> {
        let nz = Normal::new(0.0, sd).unwrap();
        (0..300)
            .map(|i| {
                let x = (i % 30) as f64 * 0.05;
                let y = (i / 30) as f64 * 0.1;
                Vector3::new(x, y, z0 + y * tilt_rad.tan() + nz.sample(rng))
            })
            .collect()
    }

    /// A view whose "ground" is a plane tilted 10 degrees through the foot of a target face is
    /// cleared; true ground (with per-sensor heights and a 1 degree sensor tilt, as the prior
    /// errors leave it) stays; a sensor with ground in only two views loses it.
    #[test]
    fn inconsistent_ground_views_are_cleared() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut sensors = Vec::new();
        let mut grounds = Vec::new();
        for j in 0..6 {
            sensors.push(0);
            // 5 mm noise: the ground roughness + range noise of a road seen at grazing angles.
            grounds.push(if j == 3 {
                patch(&mut rng, 0.0, 10f64.to_radians(), 0.005)
            } else {
                patch(&mut rng, 0.0, 0.0, 0.005)
            });
        }
        for _ in 0..6 {
            sensors.push(1);
            grounds.push(patch(&mut rng, 0.08, 1f64.to_radians(), 0.005));
        }
        for _ in 0..2 {
            sensors.push(2);
            grounds.push(patch(&mut rng, 0.0, 0.0, 0.005));
        }
        let cleared = reject_inconsistent_ground(&sensors, &mut grounds, 3);
        assert_eq!(cleared, 3, "the tilted view and sensor 2's two views");
        assert!(grounds[3].is_empty());
        for (j, g) in grounds.iter().enumerate() {
            if j != 3 && sensors[j] != 2 {
                assert_eq!(g.len(), 300, "view {j} kept");
            } else {
                assert!(g.is_empty(), "view {j} cleared");
            }
        }
    }
}
