//! Image side: sphere candidates (colour route and edge route), sub-pixel contour points,
//! robust ellipse, the sphere-specific 3-DoF centre fit and the validity checks (spec A.3).
//!
//! All fitting is done on *undistorted* pixel coordinates `q = K (X/Z, Y/Z, 1)`: each
//! distorted contour point is lifted with [`CameraModel::lift`] and re-projected through the
//! linear part `K` of the camera. The contour of the sphere is then the exact conic
//! `K^-T (c c^T - cos^2(alpha) I) K^-1`, and the 3-DoF fit minimises the Sampson distances of
//! the contour points to it over the centre `C` (camera frame).
use std::fmt;

use calib_core::camera::CameraModel;
use calib_core::lm::{self, LeastSquaresProblem, LmConfig};
use calib_core::robust::RobustLoss;
use nalgebra::{DVector, Matrix2, Matrix2x3, Matrix3, Vector2, Vector3};
use rand::Rng;

use crate::conic::{
    self, ContourRansacConfig, Ellipse, angular_coverage, ransac_sphere_contour, sampson_distance, sphere_conic_pixel,
};
use crate::error::SphereError;
use crate::image::{Image, LazyBlur, Mask, canny_from_gradients, colour_mask, connected_components, convex_hull_area};

/// Settings of the image detector. Units are in the names.
#[derive(Clone, Debug, PartialEq)]
pub struct DetectorConfig {
    /// Sphere radius, m.
    pub radius_m: f64,
    /// Nearest expected target distance, m (size prior).
    pub min_depth_m: f64,
    /// Farthest expected target distance, m (size prior).
    pub max_depth_m: f64,
    /// Target hue, degrees (colour route); `None` disables the colour route.
    pub target_hue_deg: Option<f64>,
    /// Half-width of the hue window, degrees.
    pub hue_window_deg: f64,
    /// Minimum saturation of target pixels (0..1).
    pub min_saturation: f64,
    /// Minimum value of target pixels (0..1).
    pub min_value: f64,
    /// Run the colour-agnostic edge route (Canny + circle seeds).
    pub use_edges: bool,
    /// Gaussian blur before Canny and edge profiles, px.
    pub blur_sigma_px: f64,
    /// Canny high threshold as a percentile of the gradient magnitude (0..100).
    pub canny_high_percentile: f64,
    /// Canny low threshold as a fraction of the high one.
    pub canny_low_ratio: f64,
    /// Circle seeds examined per image in the edge route, per ranking: the strongest
    /// accumulator maxima and the best circle scores (up to twice this many candidates).
    pub max_seeds: usize,
    /// Damaged / dirty targets expected: relaxes solidity, circularity, coverage and inner ratio.
    pub expect_damage: bool,
    /// Minimum angular coverage of the contour inliers (fraction of 10-degree bins).
    pub min_coverage: f64,
    /// Minimum coverage when `expect_damage`.
    pub min_coverage_damaged: f64,
    /// Largest accepted axis ratio a/b of the undistorted contour.
    pub max_axis_ratio: f64,
    /// Inlier threshold on the Sampson distance, px.
    pub inlier_px: f64,
    /// Contour points closer than this to the image border are dropped, px; the fitted
    /// contour must also stay this far inside the image.
    pub border_margin_px: f64,
    /// Largest mask-off fraction inside the ellipse (colour route).
    pub max_inner_ratio: f64,
    /// Largest inner ratio when `expect_damage`.
    pub max_inner_ratio_damaged: f64,
    /// Largest mask-on fraction outside the ellipse, relative to its area (colour route).
    pub max_outer_ratio: f64,
    /// Largest RMS Sampson distance of the inliers after the 3-DoF fit, px.
    pub max_rms_px: f64,
    /// Minimum number of contour points.
    pub min_edge_points: usize,
    /// Minimum fraction of the radial profiles whose contour point is an inlier of the final
    /// fit (a ball has a contour all round; circles found in background texture do not).
    pub min_profile_inlier_fraction: f64,
    /// Radial profiles used for sub-pixel contour points.
    pub radial_profiles: usize,
    /// Largest shift between the ellipse centre and the true centre image, px (MARSCalib 12).
    pub max_compensation_px: f64,
    /// Minimum edge contrast along a profile, grey levels per px.
    pub min_profile_contrast: f64,
    /// Optional search window: centre pixel and half size, px (prior from a rough extrinsic).
    pub search_window: Option<(Vector2<f64>, f64)>,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            radius_m: 0.1,
            min_depth_m: 1.0,
            max_depth_m: 5.0,
            target_hue_deg: None,
            hue_window_deg: 10.0,
            min_saturation: 0.4,
            min_value: 0.12,
            use_edges: true,
            blur_sigma_px: 1.2,
            canny_high_percentile: 92.0,
            canny_low_ratio: 0.5,
            max_seeds: 4,
            expect_damage: false,
            min_coverage: 0.5,
            min_coverage_damaged: 0.3,
            max_axis_ratio: 1.3,
            inlier_px: 1.5,
            border_margin_px: 5.0,
            max_inner_ratio: 0.15,
            max_inner_ratio_damaged: 0.45,
            max_outer_ratio: 0.05,
            max_rms_px: 1.0,
            min_edge_points: 30,
            min_profile_inlier_fraction: 0.5,
            radial_profiles: 180,
            max_compensation_px: 12.0,
            min_profile_contrast: 2.0,
            search_window: None,
        }
    }
}

impl DetectorConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<(), SphereError> {
        let bad = |field, value, why| Err(SphereError::InvalidConfig { field, value, why });
        if !(self.radius_m > 0.0) {
            return bad("radius_m", self.radius_m, "must be > 0");
        }
        if !(self.min_depth_m > self.radius_m) {
            return bad("min_depth_m", self.min_depth_m, "must exceed radius_m");
        }
        if !(self.max_depth_m > self.min_depth_m) {
            return bad("max_depth_m", self.max_depth_m, "must exceed min_depth_m");
        }
        if !(self.inlier_px > 0.0) {
            return bad("inlier_px", self.inlier_px, "must be > 0");
        }
        if !(self.max_axis_ratio >= 1.0) {
            return bad("max_axis_ratio", self.max_axis_ratio, "must be >= 1");
        }
        if !(self.min_coverage > 0.0 && self.min_coverage <= 1.0) {
            return bad("min_coverage", self.min_coverage, "must be in (0, 1]");
        }
        if self.radial_profiles < 16 {
            return bad("radial_profiles", self.radial_profiles as f64, "must be >= 16");
        }
        if self.target_hue_deg.is_none() && !self.use_edges {
            return bad("use_edges", 0.0, "no route enabled: set target_hue_deg or use_edges");
        }
        Ok(())
    }
}

/// Which candidate generator found the ball.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Route {
    /// Colour threshold + connected components.
    Colour,
    /// Canny + circle seeds.
    Edges,
}

/// A detected sphere in one image.
#[derive(Clone, Debug, PartialEq)]
pub struct ImageDetection {
    /// Sphere centre in the camera frame from the contour (depth from the apparent size), m.
    pub center_cam_m: Vector3<f64>,
    /// Its covariance, m^2 (strongly elongated along the viewing ray).
    pub center_cam_cov: Matrix3<f64>,
    /// Undistorted normalised image of the centre `(X/Z, Y/Z)`.
    pub center_normalised: Vector2<f64>,
    /// Its covariance (normalised units squared).
    pub center_normalised_cov: Matrix2<f64>,
    /// Image of the centre in the (distorted) image, px.
    pub center_px: Vector2<f64>,
    /// Undistorted contour ellipse (pixels of the linear part K).
    pub ellipse_undistorted: Ellipse,
    /// Distance between the undistorted ellipse centre and the true centre image, px.
    pub compensation_px: f64,
    /// RMS Sampson distance of the inliers, px.
    pub rms_px: f64,
    /// Contour points used / found.
    pub inliers: usize,
    /// Contour points found.
    pub edge_points: usize,
    /// Angular coverage of the inliers (fraction of 10-degree bins).
    pub coverage: f64,
    /// Candidate route.
    pub route: Route,
}

/// Why an image gave no usable sphere.
#[derive(Clone, Debug, PartialEq)]
pub enum ImageRejection {
    /// No candidate of plausible size was found.
    NoCandidate,
    /// Candidates were found but none passed; the reason of the best one.
    Candidate(Box<ImageRejection>),
    /// Too few contour points.
    TooFewEdges {
        /// Found.
        got: usize,
        /// Needed.
        min: usize,
    },
    /// RANSAC found no ellipse.
    EllipseFitFailed,
    /// Ellipse too elongated.
    AxisRatio {
        /// a/b.
        ratio: f64,
        /// Limit.
        max: f64,
    },
    /// Contour inliers cover too small an angle.
    LowCoverage {
        /// Fraction of 10-degree bins.
        coverage: f64,
        /// Limit.
        min: f64,
    },
    /// The contour leaves the image.
    PartlyOutsideImage,
    /// Depth from the apparent size outside the configured range.
    SizeOutOfRange {
        /// Depth, m.
        depth_m: f64,
        /// Range, m.
        min_m: f64,
        /// Range, m.
        max_m: f64,
    },
    /// Contour fit too poor.
    FitResidual {
        /// RMS Sampson distance, px.
        rms_px: f64,
        /// Limit.
        max_px: f64,
    },
    /// Too much mask-off area inside the ellipse.
    InnerRatio {
        /// Fraction.
        ratio: f64,
        /// Limit.
        max: f64,
    },
    /// Too much mask-on area outside the ellipse.
    OuterRatio {
        /// Fraction.
        ratio: f64,
        /// Limit.
        max: f64,
    },
    /// Ellipse centre vs centre image too far apart.
    CompensationTooLarge {
        /// Shift, px.
        shift_px: f64,
        /// Limit.
        max_px: f64,
    },
    /// More than one ball.
    MultipleBalls {
        /// Number of accepted, distinct detections.
        count: usize,
    },
    /// The camera model could not lift or project the contour.
    CameraDomain,
}

impl ImageRejection {
    /// Short stable key for counting.
    pub fn key(&self) -> &'static str {
        match self {
            ImageRejection::NoCandidate => "image: no candidate",
            ImageRejection::Candidate(inner) => inner.key(),
            ImageRejection::TooFewEdges { .. } => "image: too few contour points",
            ImageRejection::EllipseFitFailed => "image: no ellipse",
            ImageRejection::AxisRatio { .. } => "image: axis ratio",
            ImageRejection::LowCoverage { .. } => "image: low contour coverage",
            ImageRejection::PartlyOutsideImage => "image: ball partly outside image",
            ImageRejection::SizeOutOfRange { .. } => "image: wrong apparent size",
            ImageRejection::FitResidual { .. } => "image: contour fit residual",
            ImageRejection::InnerRatio { .. } => "image: inner ratio",
            ImageRejection::OuterRatio { .. } => "image: outer ratio",
            ImageRejection::CompensationTooLarge { .. } => "image: compensation too large",
            ImageRejection::MultipleBalls { .. } => "image: more than one ball",
            ImageRejection::CameraDomain => "image: outside camera model domain",
        }
    }
}

impl fmt::Display for ImageRejection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ImageRejection::Candidate(inner) => write!(f, "{inner}"),
            ImageRejection::TooFewEdges { got, min } => {
                write!(f, "{}: {got} < {min}", self.key())
            }
            ImageRejection::AxisRatio { ratio, max } => {
                write!(f, "{}: {ratio:.3} > {max}", self.key())
            }
            ImageRejection::LowCoverage { coverage, min } => {
                write!(f, "{}: {coverage:.2} < {min}", self.key())
            }
            ImageRejection::SizeOutOfRange { depth_m, min_m, max_m } => {
                write!(f, "{}: depth from size {depth_m:.2} m outside [{min_m}, {max_m}] m", self.key())
            }
            ImageRejection::FitResidual { rms_px, max_px } => {
                write!(f, "{}: {rms_px:.2} px > {max_px} px", self.key())
            }
            ImageRejection::InnerRatio { ratio, max } | ImageRejection::OuterRatio { ratio, max } => {
                write!(f, "{}: {ratio:.3} > {max}", self.key())
            }
            ImageRejection::CompensationTooLarge { shift_px, max_px } => {
                write!(f, "{}: {shift_px:.1} px >= {max_px} px", self.key())
            }
            ImageRejection::MultipleBalls { count } => write!(f, "{}: {count}", self.key()),
            _ => write!(f, "{}", self.key()),
        }
    }
}

/// A candidate: coarse contour pixels (distorted image) and, for the colour route, its mask.
struct Candidate {
    points: Vec<Vector2<f64>>,
    mask: Option<Mask>,
    route: Route,
    /// Pixel size of the image level the points come from, px of the full image (1 or the
    /// downsampling factor of the edge route's seed search).
    quant_px: f64,
}

/// Smallest apparent radius (px of the downsampled image) the edge route's seed search is run
/// at: the search runs on the image downsampled by the largest factor in {1, 2, 4} that keeps
/// the smallest expected ball at least this large (a 12 px circle still has ~75 rim pixels).
const MIN_SEED_RADIUS_PX: f64 = 12.0;

/// Downsampling factor of the edge route's seed search for an expected radius range.
fn seed_level(rho_min_px: f64) -> usize {
    [4usize, 2].into_iter().find(|&s| rho_min_px / s as f64 >= MIN_SEED_RADIUS_PX).unwrap_or(1)
}

/// Expected apparent radius range (px) from the size prior.
fn radius_range_px(camera: &dyn CameraModel, cfg: &DetectorConfig) -> (f64, f64) {
    let k = camera.pinhole();
    let f = 0.5 * (k.fx + k.fy);
    let rho_min = f * (cfg.radius_m / cfg.max_depth_m).asin().tan();
    let rho_max = f * (cfg.radius_m / cfg.min_depth_m).asin().tan() * 1.25;
    (rho_min, rho_max)
}

fn in_window(cfg: &DetectorConfig, x: f64, y: f64) -> bool {
    match cfg.search_window {
        None => true,
        Some((c, h)) => (x - c.x).abs() <= h && (y - c.y).abs() <= h,
    }
}

fn colour_candidates(img: &Image, hue: f64, cfg: &DetectorConfig, rho: (f64, f64)) -> Vec<Candidate> {
    let mask = colour_mask(img, hue, cfg.hue_window_deg, cfg.min_saturation, cfg.min_value).open_close().fill_holes();
    let pi = std::f64::consts::PI;
    let min_area = (0.5 * pi * rho.0 * rho.0).max(20.0);
    let max_area = 1.5 * pi * rho.1 * rho.1;
    let (min_circ, min_solid) = if cfg.expect_damage { (0.5, 0.7) } else { (0.75, 0.9) };
    let w = mask.width;
    let mut out = Vec::new();
    for comp in connected_components(&mask, min_area as usize) {
        let area = comp.area() as f64;
        if area > max_area || comp.circularity() < min_circ {
            continue;
        }
        let mut boundary = Vec::new();
        let mut hull_pts = Vec::new();
        let mut cm = Vector2::zeros();
        for &i in &comp.pixels {
            let (x, y) = ((i % w) as isize, (i / w) as isize);
            cm += Vector2::new(x as f64, y as f64);
            let edge = !mask.get(x + 1, y) || !mask.get(x - 1, y) || !mask.get(x, y + 1) || !mask.get(x, y - 1);
            if edge {
                boundary.push(Vector2::new(x as f64, y as f64));
                hull_pts.push((x as i64, y as i64));
            }
        }
        cm /= area;
        if !in_window(cfg, cm.x, cm.y) {
            continue;
        }
        let hull = convex_hull_area(&hull_pts);
        if hull > 0.0 && area / hull < min_solid {
            continue;
        }
        let mut single = Mask { width: mask.width, height: mask.height, data: vec![false; mask.data.len()] };
        for &i in &comp.pixels {
            single.data[i] = true;
        }
        out.push(Candidate { points: boundary, mask: Some(single), route: Route::Colour, quant_px: 1.0 });
    }
    out
}

/// Edge route: Canny + gradient Hough voting + circle scores on the grey version of `img`,
/// downsampled by [`seed_level`] for speed (the search only has to find and rank seeds and
/// coarse contour pixels; the contour itself is then measured on the full image).
fn edge_candidates(img: &Image, cfg: &DetectorConfig, rho: (f64, f64)) -> Vec<Candidate> {
    let level = seed_level(rho.0);
    let lf = level as f64;
    // Level pixel (i, j) is centred on full-image pixel ((i + 0.5) level - 0.5, ...).
    let to_full = |x: f64, y: f64| Vector2::new((x + 0.5) * lf - 0.5, (y + 0.5) * lf - 0.5);
    let rho = (rho.0 / lf, rho.1 / lf);
    let grey = img.grey_downsampled(level).gaussian_blur(cfg.blur_sigma_px);
    let grey = &grey;
    let (gx, gy) = grey.sobel();
    let mut mags: Vec<f32> = gx.iter().zip(&gy).map(|(a, b)| (a * a + b * b).sqrt()).collect();
    let n = mags.len();
    if n == 0 {
        return Vec::new();
    }
    let k = ((cfg.canny_high_percentile / 100.0) * (n - 1) as f64) as usize;
    let (_, hi, _) = mags.select_nth_unstable_by(k.min(n - 1), |a, b| a.total_cmp(b));
    let high = hi.max(4.0);
    let edges = canny_from_gradients(grey.width, grey.height, &gx, &gy, high * cfg.canny_low_ratio as f32, high);
    let (w, h) = (grey.width, grey.height);
    // Hough gradient voting on a half-resolution accumulator.
    let scale = 2usize;
    let (aw, ah) = (w / scale + 1, h / scale + 1);
    // Integer vote counts (exact; an integer read-modify-write is cheaper than a float one).
    let mut acc = vec![0u32; aw * ah];
    let r_lo = (0.8 * rho.0).max(3.0);
    let r_hi = (1.2 * rho.1).max(r_lo + 1.0);
    // Large textured images: every `stride`-th edge pixel votes (a ball's rim still casts
    // hundreds of votes; the accumulator only has to rank seeds, which are re-scored below).
    let stride = (edges.len() / 40_000).max(1);
    for e in edges.iter().step_by(stride) {
        let g = ((e.gx * e.gx + e.gy * e.gy) as f64).sqrt();
        if g <= 0.0 {
            continue;
        }
        let (dx, dy) = (e.gx as f64 / g, e.gy as f64 / g);
        let (ex, ey) = (e.x as f64, e.y as f64);
        let (wf, hf) = (w as f64, h as f64);
        for sign in [-1.0, 1.0] {
            let (sx, sy) = (sign * dx, sign * dy);
            let mut r = r_lo;
            while r <= r_hi {
                let x = ex + sx * r;
                let y = ey + sy * r;
                // The ray starts inside the (convex) image and its rounded coordinates are
                // monotonic in r: once outside, every further step is outside too.
                if !(x >= 0.0 && y >= 0.0 && x < wf && y < hf) {
                    break;
                }
                let (ax, ay) = (x as usize / scale, y as usize / scale);
                acc[ay * aw + ax] += 1;
                r += scale as f64;
            }
        }
    }
    // Seeds: greedy maxima with suppression of a radius rho_min / 2.
    let supp = ((0.5 * rho.0) / scale as f64).max(2.0) as isize;
    let mut seeds: Vec<Vector2<f64>> = Vec::new();
    let mut order: Vec<usize> = (0..acc.len()).filter(|&i| acc[i] > 0).collect();
    order.sort_unstable_by(|&a, &b| acc[b].cmp(&acc[a]));
    let best = order.first().map(|&i| acc[i] as f32).unwrap_or(0.0);
    let mut taken = vec![false; acc.len()];
    // Raw seeds: more accumulator maxima than will be evaluated; textured backgrounds (brick
    // walls) pile up votes without forming a circle, so the seeds are re-ranked below by how
    // much of a circle of one radius their edges form.
    let raw_limit = (6 * cfg.max_seeds).max(24);
    for &i in &order {
        if seeds.len() >= raw_limit || (acc[i] as f32) < 0.1 * best {
            break;
        }
        if taken[i] {
            continue;
        }
        let (ax, ay) = ((i % aw) as isize, (i / aw) as isize);
        for dy in -supp..=supp {
            for dx in -supp..=supp {
                let (x, y) = (ax + dx, ay + dy);
                if x >= 0 && y >= 0 && (x as usize) < aw && (y as usize) < ah {
                    taken[y as usize * aw + x as usize] = true;
                }
            }
        }
        let c = Vector2::new((ax as f64 + 0.5) * scale as f64, (ay as f64 + 0.5) * scale as f64);
        let cf = to_full(c.x, c.y);
        if in_window(cfg, cf.x, cf.y) {
            seeds.push(c);
        }
    }
    const ANGLE_BINS: usize = 72;
    let mut scored: Vec<(f64, Candidate)> = Vec::new();
    for seed in seeds {
        // Radius: mode of the distances of radially oriented edge pixels, weighted by 1/r.
        let nb = (r_hi - r_lo).ceil() as usize + 2;
        let mut hist = vec![0f64; nb];
        let mut radial = Vec::new();
        // Every edge pixel of the disc (any orientation), for the inner-ring texture test.
        let mut disc: Vec<(Vector2<f64>, f64)> = Vec::new();
        // Canny returns edges in raster order: only the rows within r_hi of the seed.
        let lo = edges.partition_point(|e| (e.y as f64) < seed.y - r_hi);
        let hi = edges.partition_point(|e| (e.y as f64) <= seed.y + r_hi);
        for e in &edges[lo..hi] {
            // Cheap exact pre-test: a column offset beyond r_hi means r > r_hi.
            if (e.x as f64 - seed.x).abs() > r_hi {
                continue;
            }
            let d = Vector2::new(e.x as f64 - seed.x, e.y as f64 - seed.y);
            let r = d.norm();
            if r > r_hi || r < 0.3 * r_lo {
                continue;
            }
            disc.push((Vector2::new(e.x as f64, e.y as f64), r));
            if r < r_lo {
                continue;
            }
            let g = ((e.gx * e.gx + e.gy * e.gy) as f64).sqrt();
            let cosang = (d.x * e.gx as f64 + d.y * e.gy as f64) / (r * g);
            if cosang.abs() < 0.85 {
                continue;
            }
            hist[(r - r_lo) as usize] += 1.0 / r;
            radial.push((Vector2::new(e.x as f64, e.y as f64), r, cosang > 0.0));
        }
        // 3-bin box smoothing before the mode.
        let mut bestb = 0;
        let mut bestv = 0.0;
        for b in 0..nb {
            let v = hist[b] + if b > 0 { hist[b - 1] } else { 0.0 } + hist.get(b + 1).copied().unwrap_or(0.0);
            if v > bestv {
                bestv = v;
                bestb = b;
            }
        }
        let rs = r_lo + bestb as f64 + 0.5;
        // Circle evidence: 5-degree sectors with an edge within a few px of the mode radius
        // (the seed is on a 2 px grid, so the band is wider than the edge), all of one
        // polarity (a ball is brighter or darker than its surround along most of its rim),
        // minus the same occupancy on a ring inside the ball (smooth on a ball, as busy as
        // the rim in background texture).
        let band = (0.04 * rs).max(3.0);
        let sector = |p: &Vector2<f64>| {
            let a = (p.y - seed.y).atan2(p.x - seed.x) + std::f64::consts::PI;
            ((a / std::f64::consts::TAU * ANGLE_BINS as f64) as usize).min(ANGLE_BINS - 1)
        };
        let mut occ_pos = [false; ANGLE_BINS];
        let mut occ_neg = [false; ANGLE_BINS];
        let mut occ_in = [false; ANGLE_BINS];
        for (p, r, outward) in &radial {
            if (r - rs).abs() <= band {
                if *outward {
                    occ_pos[sector(p)] = true;
                } else {
                    occ_neg[sector(p)] = true;
                }
            }
        }
        for (p, r) in &disc {
            if (r - (rs - 3.0 * band)).abs() <= band {
                occ_in[sector(p)] = true;
            }
        }
        let count = |o: &[bool; ANGLE_BINS]| o.iter().filter(|&&b| b).count() as f64 / ANGLE_BINS as f64;
        let score = count(&occ_pos).max(count(&occ_neg)) - count(&occ_in);
        let pts: Vec<Vector2<f64>> = radial
            .into_iter()
            .filter(|(_, r, _)| *r > 0.6 * rs && *r < 1.4 * rs)
            .map(|(p, _, _)| to_full(p.x, p.y))
            .collect();
        scored.push((score, Candidate { points: pts, mask: None, route: Route::Edges, quant_px: lf }));
    }
    // Evaluate the `max_seeds` strongest accumulator maxima and the `max_seeds` best circle
    // scores (the two rankings fail differently: votes favour busy texture, the ring score can
    // favour arcs of shading inside a smooth ball).
    let mut chosen: Vec<usize> = (0..scored.len().min(cfg.max_seeds)).collect();
    let mut by_score: Vec<usize> = (0..scored.len()).collect();
    by_score.sort_by(|&a, &b| scored[b].0.total_cmp(&scored[a].0));
    for i in by_score.into_iter().filter(|i| *i >= cfg.max_seeds).take(cfg.max_seeds) {
        chosen.push(i);
    }
    chosen.sort_unstable();
    let mut out = Vec::with_capacity(chosen.len());
    for (i, (_, c)) in scored.into_iter().enumerate() {
        if chosen.binary_search(&i).is_ok() {
            out.push(c);
        }
    }
    out
}

/// Sub-pixel contour points: for each radial profile from the coarse ellipse centre, the
/// maximum of the directional derivative within +-4 px of the coarse contour, refined by a
/// parabola through its neighbours.
fn subpixel_contour(imgs: &mut [LazyBlur<'_>], e: &Ellipse, n_profiles: usize, min_contrast: f64) -> Vec<Vector2<f64>> {
    const HALF_PX: f64 = 4.0;
    const STEP_PX: f64 = 0.5;
    let ns = (2.0 * HALF_PX / STEP_PX) as usize + 1;
    let mut out = Vec::with_capacity(n_profiles);
    let u = e.major_dir();
    let nc = imgs.len();
    let mut vals = vec![0f64; ns * nc];
    for k in 0..n_profiles {
        let t = k as f64 * std::f64::consts::TAU / n_profiles as f64;
        let d = Vector2::new(t.cos(), t.sin());
        let x = d.dot(&u);
        let y = -d.x * u.y + d.y * u.x;
        let rho = 1.0 / ((x / e.semi_major).powi(2) + (y / e.semi_minor).powi(2)).sqrt();
        let s0 = rho - HALF_PX;
        let mut ok = true;
        'samples: for i in 0..ns {
            let p = e.center + d * (s0 + i as f64 * STEP_PX);
            for (c, img) in imgs.iter_mut().enumerate() {
                match img.bilinear(p.x, p.y) {
                    Some(val) => vals[c * ns + i] = val,
                    None => {
                        ok = false;
                        break 'samples;
                    }
                }
            }
        }
        if !ok {
            continue;
        }
        // Colour edge strength: norm over channels of the directional derivative.
        let der: Vec<f64> = (1..ns - 1)
            .map(|i| {
                (0..nc)
                    .map(|c| ((vals[c * ns + i + 1] - vals[c * ns + i - 1]) / (2.0 * STEP_PX)).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .collect();
        let (mut bi, mut bv) = (0usize, 0f64);
        for (i, dv) in der.iter().enumerate() {
            if dv.abs() > bv {
                bv = dv.abs();
                bi = i;
            }
        }
        if bv < min_contrast || bi == 0 || bi + 1 >= der.len() {
            continue;
        }
        let (a, b, c) = (der[bi - 1].abs(), der[bi].abs(), der[bi + 1].abs());
        let den = a - 2.0 * b + c;
        let off = if den.abs() > 1e-12 { (0.5 * (a - c) / den).clamp(-0.5, 0.5) } else { 0.0 };
        // der[i] sits at sample i + 1.
        let s = s0 + (bi as f64 + 1.0 + off) * STEP_PX;
        out.push(e.center + d * s);
    }
    out
}

/// 3-DoF fit of the sphere centre on undistorted contour points.
struct SphereContourProblem<'a> {
    k: Matrix3<f64>,
    points: &'a [Vector2<f64>],
    radius_m: f64,
}

impl LeastSquaresProblem for SphereContourProblem<'_> {
    type Params = Vector3<f64>;
    fn num_params(&self) -> usize {
        3
    }
    fn residuals(&self, x: &Vector3<f64>) -> DVector<f64> {
        match sphere_conic_pixel(&self.k, x, self.radius_m) {
            Some(c) => {
                // Scale so that the gradient has unit length on the contour: Sampson distance.
                DVector::from_iterator(self.points.len(), self.points.iter().map(|p| conic::sampson_signed(&c, p)))
            }
            None => DVector::from_element(self.points.len(), f64::NAN),
        }
    }
    fn retract(&self, x: &Vector3<f64>, delta: &DVector<f64>) -> Vector3<f64> {
        // Relative step in depth units keeps the numeric Jacobian well scaled.
        x + Vector3::new(delta[0], delta[1], delta[2]) * x.norm()
    }
}

/// Output of the 3-DoF fit.
struct SphereFit {
    center: Vector3<f64>,
    cov: Matrix3<f64>,
    rms_px: f64,
    inliers: Vec<bool>,
}

fn fit_sphere_contour(
    k: &Matrix3<f64>,
    points: &[Vector2<f64>],
    init: Vector3<f64>,
    cfg: &DetectorConfig,
) -> Option<SphereFit> {
    let mut center = init;
    let mut inl: Vec<bool> = vec![true; points.len()];
    let mut last = None;
    for _ in 0..3 {
        let sel: Vec<Vector2<f64>> = points.iter().zip(&inl).filter(|(_, b)| **b).map(|(p, _)| *p).collect();
        if sel.len() < 6 {
            return None;
        }
        let prob = SphereContourProblem { k: *k, points: &sel, radius_m: cfg.radius_m };
        let lmcfg = LmConfig {
            loss: RobustLoss::Huber { k: 1.0 },
            max_iterations: 50,
            numeric_step: 1e-7,
            ..LmConfig::default()
        };
        let rep = lm::solve(&prob, center, &lmcfg).ok()?;
        center = rep.params;
        let conic_c = sphere_conic_pixel(k, &center, cfg.radius_m)?;
        inl = points.iter().map(|p| sampson_distance(&conic_c, p) < cfg.inlier_px).collect();
        let res: Vec<f64> = sel.iter().map(|p| sampson_distance(&conic_c, p)).filter(|d| *d < cfg.inlier_px).collect();
        let rms = (res.iter().map(|d| d * d).sum::<f64>() / res.len().max(1) as f64).sqrt();
        // Covariance in the retraction's units (relative), scaled back to metres.
        let cov = rep
            .covariance
            .map(|c| {
                let s = center.norm();
                Matrix3::from_iterator(c.iter().copied()) * (s * s)
            })
            .unwrap_or_else(|| Matrix3::identity() * f64::INFINITY);
        last = Some(SphereFit { center, cov, rms_px: rms, inliers: inl.clone() });
    }
    last
}

fn inner_outer_ratio(mask: &Mask, e: &Ellipse) -> (f64, f64) {
    let ext = e.semi_major * 1.3;
    let (x0, x1) =
        ((e.center.x - ext).floor().max(0.0) as usize, ((e.center.x + ext).ceil() as usize).min(mask.width - 1));
    let (y0, y1) =
        ((e.center.y - ext).floor().max(0.0) as usize, ((e.center.y + ext).ceil() as usize).min(mask.height - 1));
    let (mut inside, mut inside_off, mut outside_on) = (0usize, 0usize, 0usize);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let d = e.algebraic_radius(&Vector2::new(x as f64, y as f64));
            let on = mask.data[y * mask.width + x];
            if d <= 1.0 {
                inside += 1;
                if !on {
                    inside_off += 1;
                }
            } else if on {
                outside_on += 1;
            }
        }
    }
    let area = std::f64::consts::PI * e.semi_major * e.semi_minor;
    (inside_off as f64 / inside.max(1) as f64, outside_on as f64 / area.max(1.0))
}

fn undistort(camera: &dyn CameraModel, k: &Matrix3<f64>, p: &Vector2<f64>) -> Option<Vector2<f64>> {
    let b = camera.lift(p)?;
    if b.z <= 1e-9 {
        return None;
    }
    let q = k * (b / b.z);
    Some(Vector2::new(q.x, q.y))
}

fn evaluate_candidate<R: Rng + ?Sized>(
    cand: &Candidate,
    scalar: &mut [LazyBlur<'_>],
    camera: &dyn CameraModel,
    cfg: &DetectorConfig,
    rng: &mut R,
) -> Result<ImageDetection, ImageRejection> {
    let (w, h) = (scalar[0].width() as f64, scalar[0].height() as f64);
    let m = cfg.border_margin_px;
    let inside = |p: &Vector2<f64>| p.x >= m && p.y >= m && p.x <= w - 1.0 - m && p.y <= h - 1.0 - m;
    let coarse: Vec<Vector2<f64>> = cand.points.iter().filter(|p| inside(p)).copied().collect();
    // Candidates from a downsampled level have `quant_px` times fewer contour pixels.
    let min_coarse = ((cfg.min_edge_points as f64 / cand.quant_px).ceil() as usize).max(6);
    if coarse.len() < min_coarse {
        return Err(ImageRejection::TooFewEdges { got: coarse.len(), min: min_coarse });
    }
    let pin = camera.pinhole();
    let k = Matrix3::new(pin.fx, 0.0, pin.cx, 0.0, pin.fy, pin.cy, 0.0, 0.0, 1.0);
    let f = 0.5 * (pin.fx + pin.fy);
    // Coarse stage: the sphere-specific 3-point RANSAC on the bearings of the candidate edge
    // pixels (pixel-quantised, so a 2 px threshold, 1 px more per level pixel beyond the
    // first), with the size prior on every draw.
    let rays: Vec<Vector3<f64>> =
        coarse.iter().map(|p| camera.lift(p)).collect::<Option<Vec<_>>>().ok_or(ImageRejection::CameraDomain)?;
    let ccfg = ContourRansacConfig {
        radius_m: cfg.radius_m,
        min_depth_m: 0.8 * cfg.min_depth_m,
        max_depth_m: 1.25 * cfg.max_depth_m,
        inlier_rad: (1.0 + cand.quant_px).max(2.0) / f,
        iterations: 1500,
    };
    let cr = ransac_sphere_contour(&rays, &ccfg, rng).ok_or(ImageRejection::EllipseFitFailed)?;
    let coarse_inl: Vec<Vector2<f64>> = coarse.iter().zip(&cr.inliers).filter(|(_, b)| **b).map(|(p, _)| *p).collect();
    if coarse_inl.len() < min_coarse {
        return Err(ImageRejection::TooFewEdges { got: coarse_inl.len(), min: min_coarse });
    }
    // The profiles run in the distorted image: a direct ellipse fit of the distorted inliers,
    // or the undistorted contour of the coarse centre when that fit fails.
    let ce = conic::fit_ellipse_direct(&coarse_inl)
        .and_then(|c| conic::ellipse_from_conic(&c))
        .filter(|e| e.axis_ratio() < 1.5 * cfg.max_axis_ratio)
        .or_else(|| sphere_conic_pixel(&k, &cr.center, cfg.radius_m).and_then(|c| conic::ellipse_from_conic(&c)))
        .ok_or(ImageRejection::EllipseFitFailed)?;
    // The whole contour must be inside the image (a ball cut by the border is rejected).
    let ext_u = (ce.semi_major.powi(2) * ce.angle_rad.cos().powi(2)
        + ce.semi_minor.powi(2) * ce.angle_rad.sin().powi(2))
    .sqrt();
    let ext_v = (ce.semi_major.powi(2) * ce.angle_rad.sin().powi(2)
        + ce.semi_minor.powi(2) * ce.angle_rad.cos().powi(2))
    .sqrt();
    if ce.center.x - ext_u < m
        || ce.center.y - ext_v < m
        || ce.center.x + ext_u > w - 1.0 - m
        || ce.center.y + ext_v > h - 1.0 - m
    {
        return Err(ImageRejection::PartlyOutsideImage);
    }
    if let Some(mask) = &cand.mask {
        let (inner, outer) = inner_outer_ratio(mask, &ce);
        let max_inner = if cfg.expect_damage { cfg.max_inner_ratio_damaged } else { cfg.max_inner_ratio };
        if inner > max_inner {
            return Err(ImageRejection::InnerRatio { ratio: inner, max: max_inner });
        }
        if outer > cfg.max_outer_ratio {
            return Err(ImageRejection::OuterRatio { ratio: outer, max: cfg.max_outer_ratio });
        }
    }
    let fine = subpixel_contour(scalar, &ce, cfg.radial_profiles, cfg.min_profile_contrast);
    let fine: Vec<Vector2<f64>> = fine.into_iter().filter(|p| inside(p)).collect();
    if fine.len() < cfg.min_edge_points {
        return Err(ImageRejection::TooFewEdges { got: fine.len(), min: cfg.min_edge_points });
    }
    let und: Vec<Vector2<f64>> = fine
        .iter()
        .map(|p| undistort(camera, &k, p))
        .collect::<Option<Vec<_>>>()
        .ok_or(ImageRejection::CameraDomain)?;
    let fine_rays: Vec<Vector3<f64>> =
        fine.iter().map(|p| camera.lift(p)).collect::<Option<Vec<_>>>().ok_or(ImageRejection::CameraDomain)?;
    let fcfg = ContourRansacConfig { inlier_rad: cfg.inlier_px / f, iterations: 500, ..ccfg };
    let fr = ransac_sphere_contour(&fine_rays, &fcfg, rng).ok_or(ImageRejection::EllipseFitFailed)?;
    let inl_pts: Vec<Vector2<f64>> = und.iter().zip(&fr.inliers).filter(|(_, b)| **b).map(|(p, _)| *p).collect();
    if inl_pts.len() < cfg.min_edge_points {
        return Err(ImageRejection::TooFewEdges { got: inl_pts.len(), min: cfg.min_edge_points });
    }
    let init_center = fr.center;
    let fit = fit_sphere_contour(&k, &inl_pts, init_center, cfg).ok_or(ImageRejection::EllipseFitFailed)?;
    let final_inl: Vec<Vector2<f64>> = inl_pts.iter().zip(&fit.inliers).filter(|(_, b)| **b).map(|(p, _)| *p).collect();
    let conic_final = sphere_conic_pixel(&k, &fit.center, cfg.radius_m).ok_or(ImageRejection::EllipseFitFailed)?;
    let ell = conic::ellipse_from_conic(&conic_final).ok_or(ImageRejection::EllipseFitFailed)?;
    if ell.axis_ratio() > cfg.max_axis_ratio {
        return Err(ImageRejection::AxisRatio { ratio: ell.axis_ratio(), max: cfg.max_axis_ratio });
    }
    let frac = final_inl.len() as f64 / cfg.radial_profiles.max(1) as f64;
    let min_frac =
        if cfg.expect_damage { 0.5 * cfg.min_profile_inlier_fraction } else { cfg.min_profile_inlier_fraction };
    if frac < min_frac {
        return Err(ImageRejection::LowCoverage { coverage: frac, min: min_frac });
    }
    let coverage = angular_coverage(&final_inl, &ell.center);
    let min_cov = if cfg.expect_damage { cfg.min_coverage_damaged } else { cfg.min_coverage };
    if coverage < min_cov {
        return Err(ImageRejection::LowCoverage { coverage, min: min_cov });
    }
    if fit.rms_px > cfg.max_rms_px {
        return Err(ImageRejection::FitResidual { rms_px: fit.rms_px, max_px: cfg.max_rms_px });
    }
    let depth = fit.center.norm();
    if depth < cfg.min_depth_m || depth > cfg.max_depth_m {
        return Err(ImageRejection::SizeOutOfRange { depth_m: depth, min_m: cfg.min_depth_m, max_m: cfg.max_depth_m });
    }
    let c = fit.center;
    let mn = Vector2::new(c.x / c.z, c.y / c.z);
    let jm = Matrix2x3::new(1.0 / c.z, 0.0, -c.x / (c.z * c.z), 0.0, 1.0 / c.z, -c.y / (c.z * c.z));
    let cov_m = jm * fit.cov * jm.transpose();
    let center_und = Vector2::new(pin.fx * mn.x + pin.cx, pin.fy * mn.y + pin.cy);
    let compensation_px = (ell.center - center_und).norm();
    if compensation_px >= cfg.max_compensation_px {
        return Err(ImageRejection::CompensationTooLarge {
            shift_px: compensation_px,
            max_px: cfg.max_compensation_px,
        });
    }
    let center_px = camera.project(&c).ok_or(ImageRejection::CameraDomain)?;
    Ok(ImageDetection {
        center_cam_m: c,
        center_cam_cov: fit.cov,
        center_normalised: mn,
        center_normalised_cov: cov_m,
        center_px,
        ellipse_undistorted: ell,
        compensation_px,
        rms_px: fit.rms_px,
        inliers: final_inl.len(),
        edge_points: fine.len(),
        coverage,
        route: cand.route,
    })
}

/// Detects exactly one sphere of the configured radius in an image.
///
/// Both routes may run; candidates of the same ball are merged. Two or more distinct accepted
/// balls reject the image ([`ImageRejection::MultipleBalls`]).
pub fn detect_sphere<R: Rng + ?Sized>(
    img: &Image,
    camera: &dyn CameraModel,
    cfg: &DetectorConfig,
    rng: &mut R,
) -> Result<ImageDetection, ImageRejection> {
    let results = detect_sphere_candidates(img, camera, cfg, rng);
    merge_candidates(results)
}

/// Every candidate of both routes with its own outcome (for diagnostics and overlays);
/// [`detect_sphere`] merges them.
pub fn detect_sphere_candidates<R: Rng + ?Sized>(
    img: &Image,
    camera: &dyn CameraModel,
    cfg: &DetectorConfig,
    rng: &mut R,
) -> Vec<Result<ImageDetection, ImageRejection>> {
    let rho = radius_range_px(camera, cfg);
    let mut results: Vec<Result<ImageDetection, ImageRejection>> = Vec::new();
    if let Some(hue) = cfg.target_hue_deg {
        let cands = colour_candidates(img, hue, cfg, rho);
        if !cands.is_empty() {
            // Contour positions from the colour gradient of the RGB channels (the saturation
            // channel is nonlinear in the blur mixture and biases the edge by ~0.2 px).
            let mut chans = LazyBlur::channels(img, 0.7);
            for cand in cands {
                results.push(evaluate_candidate(&cand, &mut chans, camera, cfg, rng));
            }
        }
    }
    let colour_found = results.iter().any(|r| r.is_ok());
    if cfg.use_edges && !colour_found {
        let cands = edge_candidates(img, cfg, rho);
        if !cands.is_empty() {
            // Blurred lazily: the contour profiles read a thin annulus per candidate.
            let mut chans = LazyBlur::channels(img, cfg.blur_sigma_px);
            for cand in cands {
                results.push(evaluate_candidate(&cand, &mut chans, camera, cfg, rng));
            }
        }
    }
    results
}

fn merge_candidates(results: Vec<Result<ImageDetection, ImageRejection>>) -> Result<ImageDetection, ImageRejection> {
    let mut accepted: Vec<ImageDetection> = Vec::new();
    let mut first_err = None;
    for r in results {
        match r {
            Ok(d) => {
                let dup = accepted
                    .iter()
                    .position(|a| (a.center_px - d.center_px).norm() < 0.5 * a.ellipse_undistorted.semi_minor);
                match dup {
                    Some(i) => {
                        if d.inliers > accepted[i].inliers {
                            accepted[i] = d;
                        }
                    }
                    None => accepted.push(d),
                }
            }
            Err(e) => {
                if first_err.is_none() {
                    first_err = Some(e);
                }
            }
        }
    }
    match accepted.len() {
        1 => Ok(accepted.remove(0)),
        0 => Err(match first_err {
            Some(e) => ImageRejection::Candidate(Box::new(e)),
            None => ImageRejection::NoCandidate,
        }),
        n => Err(ImageRejection::MultipleBalls { count: n }),
    }
}
