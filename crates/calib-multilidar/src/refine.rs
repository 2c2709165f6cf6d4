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
use crate::registration::{PLANE_GATE_SIGMAS, RegistrationConfig, build_surfels};
use nalgebra::{Isometry3, Matrix6, Vector3, Vector6};

/// One view for the refinement.
#[derive(Debug, Clone)]
pub(crate) struct SensorView {
    pub(crate) sensor: usize,
    pub(crate) world_from_vehicle: Isometry3<f64>,
    pub(crate) world_pts: Vec<Vector3<f64>>,
}

/// Point-to-plane gate of the first iteration (m), shrinking by `GATE_SHRINK` per iteration
/// down to the registration's own gate.
const INITIAL_GATE_M: f64 = 0.6;
/// Per-iteration shrink factor of the gate.
const GATE_SHRINK: f64 = 0.7;
/// Damping relative to the mean Hessian diagonal.
const DAMPING: f64 = 1e-4;

/// Returns the correction `C_s` per sensor (identity for the reference and absent sensors): the
/// refined extrinsic is `C_s * vehicle_from_lidar_s`.
pub(crate) fn refine_relative(
    views: &[SensorView],
    n_sensors: usize,
    reference: usize,
    cfg: &RegistrationConfig,
    iterations: usize,
) -> Vec<Isometry3<f64>> {
    let mut corr = vec![Isometry3::identity(); n_sensors];
    let st2 = cfg.centre_spacing_m.powi(2);
    for it in 0..iterations {
        // Wide gate first so a sensor still off by decimetres is pulled in, then the fine one.
        let gate_floor = INITIAL_GATE_M * GATE_SHRINK.powi(it as i32);
        let huber = cfg.huber_m.max(gate_floor / PLANE_GATE_SIGMAS);
        let moved: Vec<Vec<Vector3<f64>>> = views
            .iter()
            .map(|v| {
                let t = v.world_from_vehicle * corr[v.sensor] * v.world_from_vehicle.inverse();
                v.world_pts.iter().map(|p| t.transform_point(&(*p).into()).coords).collect()
            })
            .collect();
        let union: Vec<Vector3<f64>> = moved.iter().flatten().copied().collect();
        let surfels = build_surfels(&union, cfg.centre_spacing_m, cfg);
        if surfels.is_empty() {
            break;
        }
        let sx: Vec<Vector3<f64>> = surfels.iter().map(|s| s.x).collect();
        let grid = Grid::new(&sx, cfg.centre_spacing_m.max(0.5 * gate_floor));
        let mut h = vec![Matrix6::<f64>::zeros(); n_sensors];
        let mut g = vec![Vector6::<f64>::zeros(); n_sensors];
        for (v, pts) in views.iter().zip(&moved) {
            if v.sensor == reference {
                continue;
            }
            let rinv = v.world_from_vehicle.rotation.inverse();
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
            break;
        }
    }
    corr
}
