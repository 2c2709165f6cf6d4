//! Target extraction from a world-frame sweep: crop to a box, remove the ground plane (RANSAC on
//! near-horizontal planes), keep structure standing above it, remove sparse outliers, and check
//! the remaining extent (spec B.3).

use crate::mathx::{Grid, voxel_downsample};
use nalgebra::Vector3;
use rand::Rng;

/// Axis-aligned world box (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldBox {
    /// Lower corner.
    pub min: Vector3<f64>,
    /// Upper corner.
    pub max: Vector3<f64>,
}

impl WorldBox {
    /// Whether `p` lies inside.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        p.x >= self.min.x
            && p.y >= self.min.y
            && p.z >= self.min.z
            && p.x <= self.max.x
            && p.y <= self.max.y
            && p.z <= self.max.z
    }
}

/// Settings of the per-sweep extraction.
#[derive(Debug, Clone, PartialEq)]
pub struct ExtractConfig {
    /// RANSAC inlier distance of the ground plane (m).
    pub ground_distance_m: f64,
    /// Keep points at least this high above the ground plane (m).
    pub min_height_above_ground_m: f64,
    /// Largest tilt of a plane accepted as ground (rad).
    pub ground_max_tilt_rad: f64,
    /// RANSAC iterations.
    pub ransac_iterations: usize,
    /// Radius of the outlier test (m).
    pub outlier_radius_m: f64,
    /// Neighbours needed within that radius (excluding the point).
    pub outlier_min_neighbours: usize,
    /// Fewest target points for a usable sweep.
    pub min_points: usize,
    /// Smallest x-y area of the target points' bounding box (m^2).
    pub min_area_m2: f64,
    /// Ground points returned with the target by [`extract_target_and_ground`], at most this
    /// many per target point (evenly strided; 0: none). The ground around the target is one
    /// plane every sensor sees, even where their views of the target share no surface: it
    /// fixes each view's height and tilt, which the target's grazing top faces determine only
    /// weakly (a sensor that sees the target from one side can otherwise trade its pitch
    /// against its height, and a sensor its height against the others').
    pub ground_points_per_target_point: f64,
}

impl Default for ExtractConfig {
    fn default() -> Self {
        Self {
            ground_distance_m: 0.03,
            min_height_above_ground_m: 0.10,
            ground_max_tilt_rad: 20f64.to_radians(),
            ransac_iterations: 200,
            outlier_radius_m: 0.5,
            outlier_min_neighbours: 10,
            min_points: 50,
            min_area_m2: 0.3,
            ground_points_per_target_point: 1.0,
        }
    }
}

/// Largest share of a sweep's box points below its ground plane for the plane to count as the
/// ground in [`extract_target_and_ground`].
const MAX_BELOW_GROUND_SHARE: f64 = 0.02;

/// Why a sweep gave no target.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExtractFailure {
    /// Fewer than `min_points` in the box (target not in view).
    NotInView,
    /// Too few points left above the ground.
    TooFewAboveGround,
    /// Bounding box smaller than `min_area_m2`.
    TooSmall,
}

/// A near-horizontal plane `n . p = d` with `n.z > 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// Unit normal (upwards).
    pub normal: Vector3<f64>,
    /// Offset (m).
    pub d: f64,
}

/// RANSAC ground plane among near-horizontal planes; `None` when no plane has 3 inliers.
pub fn fit_ground<R: Rng>(pts: &[Vector3<f64>], cfg: &ExtractConfig, rng: &mut R) -> Option<Plane> {
    if pts.len() < 3 {
        return None;
    }
    let cos_tilt = cfg.ground_max_tilt_rad.cos();
    // Hypotheses first (the generator's draws in the same order), then their counts; a count
    // stops once the hypothesis can no longer beat the best so far (it only wins with more).
    let hyps: Vec<Option<Plane>> = (0..cfg.ransac_iterations)
        .map(|_| {
            let a = pts[rng.random_range(0..pts.len())];
            let b = pts[rng.random_range(0..pts.len())];
            let c = pts[rng.random_range(0..pts.len())];
            let n = (b - a).cross(&(c - a));
            let nn = n.norm();
            if nn < 1e-9 {
                return None;
            }
            let mut n = n / nn;
            if n.z < 0.0 {
                n = -n;
            }
            (n.z >= cos_tilt).then(|| Plane { normal: n, d: n.dot(&a) })
        })
        .collect();
    let mut best: Option<(usize, Plane)> = None;
    for pl in hyps.into_iter().flatten() {
        let need = best.map_or(0, |(bc, _)| bc + 1);
        let mut count = 0usize;
        for (i, p) in pts.iter().enumerate() {
            if (pl.normal.dot(p) - pl.d).abs() < cfg.ground_distance_m {
                count += 1;
            }
            if count + (pts.len() - 1 - i) < need {
                break;
            }
        }
        if best.is_none() || count >= need {
            best = Some((count, pl));
        }
    }
    best.filter(|(c, _)| *c >= 3).map(|(_, p)| p)
}

/// Removes points with fewer than `min_neighbours` others within `radius`.
pub fn remove_outliers(pts: &[Vector3<f64>], radius: f64, min_neighbours: usize) -> Vec<Vector3<f64>> {
    let grid = Grid::new(pts, radius);
    let r2 = radius * radius;
    // Independent per point: threads over points, counting stops at `min_neighbours`.
    let keep = crate::mathx::par_map(pts, |i, p| grid.has_neighbours(pts, p, r2, i, min_neighbours));
    pts.iter().zip(keep).filter(|(_, k)| *k).map(|(p, _)| *p).collect()
}

/// Extracts the target points of one world-frame sweep.
pub fn extract_target<R: Rng>(
    world_pts: &[Vector3<f64>],
    bx: &WorldBox,
    cfg: &ExtractConfig,
    rng: &mut R,
) -> Result<Vec<Vector3<f64>>, ExtractFailure> {
    extract_target_and_ground(world_pts, bx, cfg, rng).map(|(t, _)| t)
}

/// Target points and ground points of one sweep (world).
pub type TargetAndGround = (Vec<Vector3<f64>>, Vec<Vector3<f64>>);

/// Like [`extract_target`], and also the ground points in the box (on the sweep's ground plane,
/// at most `ground_points_per_target_point` per target point, evenly strided; empty when that
/// is 0 or no ground plane was found). `(target, ground)`.
pub fn extract_target_and_ground<R: Rng>(
    world_pts: &[Vector3<f64>],
    bx: &WorldBox,
    cfg: &ExtractConfig,
    rng: &mut R,
) -> Result<TargetAndGround, ExtractFailure> {
    let inside: Vec<Vector3<f64>> = world_pts.iter().filter(|p| bx.contains(p)).copied().collect();
    if inside.len() < cfg.min_points {
        return Err(ExtractFailure::NotInView);
    }
    let ground = fit_ground(&inside, cfg, rng);
    let above: Vec<Vector3<f64>> = match ground {
        Some(pl) => {
            inside.iter().filter(|p| pl.normal.dot(p) - pl.d >= cfg.min_height_above_ground_m).copied().collect()
        }
        None => inside.clone(),
    };
    let kept = remove_outliers(&above, cfg.outlier_radius_m, cfg.outlier_min_neighbours);
    if kept.len() < cfg.min_points {
        return Err(ExtractFailure::TooFewAboveGround);
    }
    let (mut lo, mut hi) = (kept[0], kept[0]);
    for p in &kept {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    if (hi.x - lo.x) * (hi.y - lo.y) < cfg.min_area_m2 {
        return Err(ExtractFailure::TooSmall);
    }
    let mut ground_pts = Vec::new();
    // Only a plane at the bottom of the box's points is ground: a view that sees little ground
    // finds its largest horizontal plane on a top face of the target, with target below it.
    let below =
        ground.map_or(0, |pl| inside.iter().filter(|p| pl.normal.dot(p) - pl.d < -2.0 * cfg.ground_distance_m).count());
    if let Some(pl) = ground
        && cfg.ground_points_per_target_point > 0.0
        && (below as f64) < MAX_BELOW_GROUND_SHARE * inside.len() as f64
    {
        let on: Vec<Vector3<f64>> =
            inside.iter().filter(|p| (pl.normal.dot(p) - pl.d).abs() < cfg.ground_distance_m).copied().collect();
        let cap = (cfg.ground_points_per_target_point * kept.len() as f64).ceil() as usize;
        if cap > 0 && !on.is_empty() {
            let stride = on.len().div_ceil(cap).max(1);
            ground_pts.extend(on.iter().step_by(stride));
        }
    }
    Ok((kept, ground_pts))
}

/// Automatic target box: in every sweep its own ground plane (so a sensor's tilt error cannot
/// lift far ground into "structure"), the points standing above it, then clusters of those on a
/// voxel grid over all sweeps; the cluster seen by the most sweeps (ties: most points) whose
/// horizontal extent is at most `max_extent_m` wins. Returns its box grown by `margin_m`, down to
/// the ground.
pub fn auto_target_box<R: Rng>(
    sweeps: &[Vec<Vector3<f64>>],
    cfg: &ExtractConfig,
    max_extent_m: f64,
    margin_m: f64,
    rng: &mut R,
) -> Option<WorldBox> {
    const CLUSTER_VOXEL_M: f64 = 0.25;
    const SAMPLE_VOXEL_M: f64 = 0.1;
    let cell = CLUSTER_VOXEL_M;
    let mut above_per_sweep: Vec<Vec<Vector3<f64>>> = Vec::with_capacity(sweeps.len());
    let mut ground_z = Vec::new();
    for s in sweeps {
        let sample = voxel_downsample(s, SAMPLE_VOXEL_M);
        let Some(ground) = fit_ground(&sample, cfg, rng) else {
            above_per_sweep.push(Vec::new());
            continue;
        };
        ground_z.push(ground.d / ground.normal.z);
        let min_h = cfg.min_height_above_ground_m.max(cfg.ground_distance_m * 3.0);
        let above: Vec<Vector3<f64>> =
            sample.into_iter().filter(|p| ground.normal.dot(p) - ground.d >= min_h).collect();
        above_per_sweep.push(above);
    }
    // Connected components of occupied voxels (26-neighbourhood).
    let mut occ: std::collections::BTreeMap<(i64, i64, i64), usize> = std::collections::BTreeMap::new();
    for p in above_per_sweep.iter().flatten() {
        occ.entry(crate::mathx::voxel_key(p, cell)).or_insert(usize::MAX);
    }
    if occ.is_empty() {
        return None;
    }
    let keys: Vec<(i64, i64, i64)> = occ.keys().copied().collect();
    let mut n_clusters = 0usize;
    for k in &keys {
        if occ[k] != usize::MAX {
            continue;
        }
        let id = n_clusters;
        n_clusters += 1;
        let mut stack = vec![*k];
        occ.insert(*k, id);
        while let Some(c) = stack.pop() {
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let nk = (c.0 + dx, c.1 + dy, c.2 + dz);
                        if let Some(v) = occ.get_mut(&nk)
                            && *v == usize::MAX
                        {
                            *v = id;
                            stack.push(nk);
                        }
                    }
                }
            }
        }
    }
    let mut lo = vec![Vector3::repeat(f64::INFINITY); n_clusters];
    let mut hi = vec![Vector3::repeat(f64::NEG_INFINITY); n_clusters];
    let mut npts = vec![0usize; n_clusters];
    let mut seen = vec![0usize; n_clusters];
    for above in &above_per_sweep {
        let mut hit = vec![false; n_clusters];
        for p in above {
            let id = occ[&crate::mathx::voxel_key(p, cell)];
            lo[id] = lo[id].inf(p);
            hi[id] = hi[id].sup(p);
            npts[id] += 1;
            hit[id] = true;
        }
        for (c, h) in seen.iter_mut().zip(hit) {
            *c += usize::from(h);
        }
    }
    let best = (0..n_clusters)
        .filter(|&i| {
            let e = hi[i] - lo[i];
            e.x <= max_extent_m && e.y <= max_extent_m && npts[i] >= 3
        })
        .max_by_key(|&i| (seen[i], npts[i]))?;
    let zg = crate::mathx::median(&ground_z);
    Some(WorldBox {
        min: Vector3::new(lo[best].x - margin_m, lo[best].y - margin_m, zg - margin_m),
        max: hi[best] + Vector3::repeat(margin_m),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn removes_ground_keeps_box() {
        let mut pts = Vec::new();
        for i in 0..40 {
            for j in 0..40 {
                pts.push(Vector3::new(i as f64 * 0.1, j as f64 * 0.1, 0.0));
            }
        }
        for i in 0..20 {
            for j in 0..20 {
                pts.push(Vector3::new(1.5, 1.0 + i as f64 * 0.05, 0.2 + j as f64 * 0.05));
                pts.push(Vector3::new(1.0 + i as f64 * 0.05, 1.0, 0.2 + j as f64 * 0.05));
            }
        }
        let bx = WorldBox { min: Vector3::new(-1.0, -1.0, -1.0), max: Vector3::new(5.0, 5.0, 3.0) };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let out = extract_target(&pts, &bx, &ExtractConfig::default(), &mut rng).unwrap();
        assert!(out.iter().all(|p| p.z > 0.1));
        assert!(out.len() >= 700, "kept {}", out.len());
        // With the ground: at most one ground point per target point, all on the ground.
        let (t, g) = extract_target_and_ground(&pts, &bx, &ExtractConfig::default(), &mut rng).unwrap();
        assert_eq!(t.len(), out.len());
        assert!(!g.is_empty() && g.len() <= t.len() && g.iter().all(|p| p.z.abs() < 1e-9), "{}", g.len());
        let auto = auto_target_box(&[pts], &ExtractConfig::default(), 3.0, 0.5, &mut rng).unwrap();
        assert!(auto.contains(&Vector3::new(1.3, 1.3, 0.5)));
        assert!(!auto.contains(&Vector3::new(3.9, 3.9, 0.0)));
    }
}
