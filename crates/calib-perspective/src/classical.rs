//! Training-free perspective fields from a grey image (spec §6.1): a line-segment detector
//! (gradient level-line region growing, after LSD without its a-contrario validation),
//! vertical and horizontal vanishing points by RANSAC, the focal length from their
//! orthogonality, a dense non-parametric up field from the vertical segments and a latitude
//! field rendered from the estimated (f, up). Distorted images (the alternation of §6.2) are
//! not handled here: lines are assumed straight.
use nalgebra::{Matrix3, Vector2, Vector3};
use rand::Rng;

use crate::{Error, FieldObservation, PerspectiveFields};

/// A grey image, row major, luminance in any linear unit.
#[derive(Debug, Clone, PartialEq)]
pub struct GrayImage {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// `width * height` luminance values.
    pub data: Vec<f32>,
}

impl GrayImage {
    /// From 8-bit luminance; `Err` if the buffer size does not match.
    pub fn from_u8(width: usize, height: usize, data: &[u8]) -> Result<Self, Error> {
        if data.len() != width * height || width < 3 || height < 3 {
            return Err(Error::ImageSize { got: data.len(), expected: width * height, width, height });
        }
        Ok(Self { width, height, data: data.iter().map(|&v| v as f32).collect() })
    }
}

/// A line segment, pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// First end point.
    pub p0: Vector2<f64>,
    /// Second end point.
    pub p1: Vector2<f64>,
}

impl Segment {
    /// Length, pixels.
    pub fn length(&self) -> f64 {
        (self.p1 - self.p0).norm()
    }
}

/// Settings of the extraction.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassicalConfig {
    /// Minimum gradient magnitude (grey levels per pixel) of a segment pixel.
    pub min_gradient: f64,
    /// Level-line angle tolerance of region growing, radians (LSD: 22.5°).
    pub angle_tolerance_rad: f64,
    /// Keep segments longer than this fraction of the image diagonal (spec: 2 %).
    pub min_length_fraction: f64,
    /// Segments within this angle of the image vertical are VVP candidates (|roll| prior).
    pub vertical_prior_rad: f64,
    /// Inlier angle of a segment to a vanishing point, radians (spec: 1.5°).
    pub inlier_angle_rad: f64,
    /// RANSAC hypotheses per vanishing point.
    pub ransac_iterations: usize,
    /// Minimum fraction of the candidate length a vanishing point must explain.
    pub min_inlier_fraction: f64,
    /// Field resolution (the image is divided by this integer factor).
    pub field_scale: usize,
    /// Width of the up-field smoothing kernel as a fraction of max(W, H) (spec: 5–8 %).
    pub kernel_fraction: f64,
    /// Confidence of the rendered latitude field (spec: 0.2).
    pub latitude_confidence: f32,
    /// Principal point; `None`: image centre.
    pub principal_point: Option<[f64; 2]>,
}

impl Default for ClassicalConfig {
    fn default() -> Self {
        Self {
            min_gradient: 8.0,
            angle_tolerance_rad: 22.5f64.to_radians(),
            min_length_fraction: 0.02,
            vertical_prior_rad: 45f64.to_radians(),
            inlier_angle_rad: 1.5f64.to_radians(),
            ransac_iterations: 300,
            min_inlier_fraction: 0.05,
            field_scale: 4,
            kernel_fraction: 0.06,
            latitude_confidence: 0.2,
            principal_point: None,
        }
    }
}

/// Result of the extraction.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassicalFields {
    /// The fields, ready for [`crate::Calibrator::push`] (with `effective_samples` set to
    /// the number of vertical segments).
    pub observation: FieldObservation,
    /// Segments found.
    pub segments: Vec<Segment>,
    /// Vertical vanishing point (homogeneous, pixels).
    pub vertical_vp: Vector3<f64>,
    /// Horizontal vanishing points (homogeneous, pixels).
    pub horizontal_vps: Vec<Vector3<f64>>,
    /// Focal length from orthogonality, pixels (`None` without a usable horizontal VP).
    pub focal_px: Option<f64>,
    /// Up direction in the camera frame (needs the focal length).
    pub up_in_camera: Option<Vector3<f64>>,
}

/// Line-segment detection by region growing on the level-line field.
pub fn detect_segments(img: &GrayImage, cfg: &ClassicalConfig) -> Vec<Segment> {
    let (w, h) = (img.width, img.height);
    let at = |x: usize, y: usize| img.data[y * w + x] as f64;
    let mut mag = vec![0.0f64; w * h];
    let mut ang = vec![0.0f64; w * h];
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            // 2x2-style central gradient (LSD uses 2x2; Sobel is smoother).
            let gx = (at(x + 1, y - 1) + 2.0 * at(x + 1, y) + at(x + 1, y + 1)
                - at(x - 1, y - 1)
                - 2.0 * at(x - 1, y)
                - at(x - 1, y + 1))
                / 8.0;
            let gy = (at(x - 1, y + 1) + 2.0 * at(x, y + 1) + at(x + 1, y + 1)
                - at(x - 1, y - 1)
                - 2.0 * at(x, y - 1)
                - at(x + 1, y - 1))
                / 8.0;
            mag[y * w + x] = (gx * gx + gy * gy).sqrt();
            // Level-line angle: perpendicular to the gradient.
            ang[y * w + x] = gx.atan2(-gy);
        }
    }
    let mut order: Vec<usize> = (0..w * h).filter(|&i| mag[i] > cfg.min_gradient).collect();
    order.sort_by(|&a, &b| mag[b].total_cmp(&mag[a]));
    let mut used = vec![false; w * h];
    let min_len = cfg.min_length_fraction * ((w * w + h * h) as f64).sqrt();
    let mut out = Vec::new();
    let ang_diff = |a: f64, b: f64| {
        let d = (a - b).rem_euclid(std::f64::consts::TAU);
        d.min(std::f64::consts::TAU - d)
    };
    for &seed in &order {
        if used[seed] {
            continue;
        }
        let mut region = vec![seed];
        used[seed] = true;
        let (mut sx, mut sy) = (ang[seed].cos(), ang[seed].sin());
        let mut theta = ang[seed];
        let mut k = 0;
        while k < region.len() {
            let i = region[k];
            k += 1;
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (nx, ny) = (x + dx, y + dy);
                    if nx < 1 || ny < 1 || nx >= w as i64 - 1 || ny >= h as i64 - 1 {
                        continue;
                    }
                    let j = ny as usize * w + nx as usize;
                    if used[j] || mag[j] <= cfg.min_gradient || ang_diff(ang[j], theta) > cfg.angle_tolerance_rad {
                        continue;
                    }
                    used[j] = true;
                    region.push(j);
                    sx += ang[j].cos();
                    sy += ang[j].sin();
                    theta = sy.atan2(sx);
                }
            }
        }
        if (region.len() as f64) < min_len {
            continue;
        }
        // Weighted PCA of the region: principal axis is the segment.
        let wsum: f64 = region.iter().map(|&i| mag[i]).sum();
        let (mut mx, mut my) = (0.0, 0.0);
        for &i in &region {
            mx += mag[i] * (i % w) as f64;
            my += mag[i] * (i / w) as f64;
        }
        mx /= wsum;
        my /= wsum;
        let (mut cxx, mut cxy, mut cyy) = (0.0, 0.0, 0.0);
        for &i in &region {
            let (dx, dy) = ((i % w) as f64 - mx, (i / w) as f64 - my);
            cxx += mag[i] * dx * dx;
            cxy += mag[i] * dx * dy;
            cyy += mag[i] * dy * dy;
        }
        let tr = cxx + cyy;
        let det = cxx * cyy - cxy * cxy;
        let l1 = tr / 2.0 + (tr * tr / 4.0 - det).max(0.0).sqrt();
        let l2 = tr - l1;
        let dir = Vector2::new(l1 - cyy, cxy);
        let dir = if dir.norm() > 1e-12 { dir.normalize() } else { Vector2::new(1.0, 0.0) };
        let (mut tmin, mut tmax) = (f64::INFINITY, f64::NEG_INFINITY);
        for &i in &region {
            let t = ((i % w) as f64 - mx) * dir.x + ((i / w) as f64 - my) * dir.y;
            tmin = tmin.min(t);
            tmax = tmax.max(t);
        }
        let len = tmax - tmin;
        // Thin regions only (width² / length² small): rejects blobs and corners.
        if len >= min_len && l2 / l1.max(1e-12) < 0.02 {
            let c = Vector2::new(mx, my);
            out.push(Segment { p0: c + dir * tmin, p1: c + dir * tmax });
        }
    }
    out
}

/// Homogeneous line of a segment in centred, scaled coordinates, `|l_xy| = 1`.
fn line_of(s: &Segment, c: &Vector2<f64>, scale: f64) -> Vector3<f64> {
    let a = Vector3::new((s.p0.x - c.x) / scale, (s.p0.y - c.y) / scale, 1.0);
    let b = Vector3::new((s.p1.x - c.x) / scale, (s.p1.y - c.y) / scale, 1.0);
    let l = a.cross(&b);
    l / l.xy().norm().max(1e-300)
}

/// Angle between a segment and the line from its midpoint to the VP (works at infinity).
fn vp_angle(s: &Segment, v: &Vector3<f64>, c: &Vector2<f64>, scale: f64) -> f64 {
    let m = ((s.p0 + s.p1) / 2.0 - c) / scale;
    let d = (s.p1 - s.p0).normalize();
    let to = Vector2::new(v.x - m.x * v.z, v.y - m.y * v.z);
    if to.norm() < 1e-300 {
        return 0.0;
    }
    let cosang = (d.dot(&to) / to.norm()).abs().min(1.0);
    cosang.acos()
}

/// Weighted least-squares VP: smallest eigenvector of Σ w l lᵀ.
fn refine_vp(lines: &[(Vector3<f64>, f64)]) -> Vector3<f64> {
    let mut m = Matrix3::zeros();
    for (l, w) in lines {
        m += l * l.transpose() * *w;
    }
    let e = nalgebra::SymmetricEigen::new(m);
    let i = e.eigenvalues.imin();
    e.eigenvectors.column(i).into_owned()
}

/// Smallest |y| offset of a vertical vanishing point from the principal point, in units of
/// max(W, H) (a VP inside this band would mean |pitch| well above 45° for usual fields of view).
const MIN_VVP_OFFSET: f64 = 0.6;

struct VpFit {
    vp: Vector3<f64>,
    inliers: Vec<usize>,
    length: f64,
}

#[allow(clippy::too_many_arguments)]
fn ransac_vp<R: Rng + ?Sized>(
    segs: &[Segment],
    cand: &[usize],
    pool: &[usize],
    c: &Vector2<f64>,
    scale: f64,
    cfg: &ClassicalConfig,
    vertical: bool,
    rng: &mut R,
) -> Option<VpFit> {
    if cand.len() < 2 {
        return None;
    }
    let mut best: Option<VpFit> = None;
    for _ in 0..cfg.ransac_iterations {
        let a = cand[rng.random_range(0..cand.len())];
        let b = cand[rng.random_range(0..cand.len())];
        if a == b {
            continue;
        }
        let v = line_of(&segs[a], c, scale).cross(&line_of(&segs[b], c, scale));
        if v.norm() < 1e-12 {
            continue;
        }
        // |pitch| <= 45° prior: the vertical VP lies outside the image, above or below it (a VP
        // near the centre is a receding horizontal direction whose segments radiate at all angles).
        if vertical && v.z.abs() > 1e-12 && (v.y / v.z).abs() < MIN_VVP_OFFSET {
            continue;
        }
        let inl: Vec<usize> =
            pool.iter().copied().filter(|&i| vp_angle(&segs[i], &v, c, scale) < cfg.inlier_angle_rad).collect();
        let length: f64 = inl.iter().map(|&i| segs[i].length()).sum();
        if best.as_ref().is_none_or(|b| length > b.length) {
            best = Some(VpFit { vp: v, inliers: inl, length });
        }
    }
    let mut b = best?;
    let lines: Vec<(Vector3<f64>, f64)> =
        b.inliers.iter().map(|&i| (line_of(&segs[i], c, scale), segs[i].length())).collect();
    if lines.len() >= 2 {
        b.vp = refine_vp(&lines);
    }
    Some(b)
}

/// Fields of one grey image: segments → vanishing points → focal → dense fields.
pub fn extract_fields<R: Rng + ?Sized>(
    img: &GrayImage,
    cfg: &ClassicalConfig,
    rng: &mut R,
) -> Result<ClassicalFields, Error> {
    if img.data.len() != img.width * img.height || img.width < 3 || img.height < 3 {
        return Err(Error::ImageSize {
            got: img.data.len(),
            expected: img.width * img.height,
            width: img.width,
            height: img.height,
        });
    }
    let (w, h) = (img.width as f64, img.height as f64);
    let segs = detect_segments(img, cfg);
    const MIN_SEGMENTS: usize = 4;
    let min_len = cfg.min_length_fraction * (w * w + h * h).sqrt();
    if segs.len() < MIN_SEGMENTS {
        return Err(Error::TooFewSegments { found: segs.len(), min: MIN_SEGMENTS, min_length_px: min_len });
    }
    let pp = cfg.principal_point.unwrap_or([(w - 1.0) / 2.0, (h - 1.0) / 2.0]);
    let c = Vector2::new(pp[0], pp[1]);
    let scale = w.max(h);
    let all: Vec<usize> = (0..segs.len()).collect();
    let near_vertical: Vec<usize> = all
        .iter()
        .copied()
        .filter(|&i| {
            let d = segs[i].p1 - segs[i].p0;
            d.x.abs().atan2(d.y.abs()) < cfg.vertical_prior_rad
        })
        .collect();
    let cand_len: f64 = near_vertical.iter().map(|&i| segs[i].length()).sum();
    let vfit = ransac_vp(&segs, &near_vertical, &near_vertical, &c, scale, cfg, true, rng);
    let frac = vfit.as_ref().map_or(0.0, |v| v.length / cand_len.max(1e-300));
    let Some(vfit) = vfit.filter(|_| frac >= cfg.min_inlier_fraction.max(0.2)) else {
        return Err(Error::NoVerticalVanishingPoint {
            inlier_fraction: frac,
            min_fraction: cfg.min_inlier_fraction.max(0.2),
            candidates: near_vertical.len(),
        });
    };
    let total_len: f64 = segs.iter().map(|s| s.length()).sum();
    let mut rest: Vec<usize> = all.iter().copied().filter(|i| !vfit.inliers.contains(i)).collect();
    let mut hvps = Vec::new();
    for _ in 0..2 {
        let Some(fit) = ransac_vp(&segs, &rest, &rest, &c, scale, cfg, false, rng) else { break };
        if fit.length < cfg.min_inlier_fraction * total_len {
            break;
        }
        rest.retain(|i| !fit.inliers.contains(i));
        hvps.push(fit.vp);
    }
    // Focal from orthogonality (centred, scaled coordinates): f² = −(V'·h')/(V_w h_w).
    let v = vfit.vp;
    let mut f2s: Vec<f64> = hvps
        .iter()
        .map(|hv| -(v.x * hv.x + v.y * hv.y) / (v.z * hv.z))
        .filter(|f2| f2.is_finite() && *f2 > 0.0)
        .collect();
    if f2s.is_empty() && hvps.len() == 2 {
        let (a, b) = (hvps[0], hvps[1]);
        let f2 = -(a.x * b.x + a.y * b.y) / (a.z * b.z);
        if f2.is_finite() && f2 > 0.0 {
            f2s.push(f2);
        }
    }
    f2s.sort_by(f64::total_cmp);
    let focal_px = f2s.get(f2s.len() / 2).map(|f2| f2.sqrt() * scale);
    let up_in_camera = focal_px.map(|f| {
        let fs = f / scale;
        let u = Vector3::new(v.x / fs, v.y / fs, v.z).normalize();
        // Image-up prior (|roll| < 90°): the up vector points to −y.
        if u.y > 0.0 { -u } else { u }
    });
    // Dense up field on the field grid from the VVP inlier segments.
    let s = cfg.field_scale.max(1);
    let (fw, fh) = (img.width / s, img.height / s);
    let n = fw * fh;
    let sigma = cfg.kernel_fraction * scale;
    let mut up = vec![[0.0f32, -1.0]; n];
    let mut up_c = vec![0.0f32; n];
    let mut lat = vec![0.0f32; n];
    let mut lat_c = vec![0.0f32; n];
    let vert: Vec<&Segment> = vfit.inliers.iter().map(|&i| &segs[i]).collect();
    let w0: f64 = vert.iter().map(|s| s.length()).sum::<f64>() / vert.len().max(1) as f64;
    let sf = s as f64;
    for row in 0..fh {
        for col in 0..fw {
            let p = Vector2::new(sf * col as f64 + (sf - 1.0) / 2.0, sf * row as f64 + (sf - 1.0) / 2.0);
            let (mut tx, mut ty, mut wsum) = (0.0, 0.0, 0.0);
            for sg in &vert {
                let d = sg.p1 - sg.p0;
                let len = d.norm();
                let t = ((p - sg.p0).dot(&d) / (len * len)).clamp(0.0, 1.0);
                let dist2 = (sg.p0 + d * t - p).norm_squared();
                let wgt = len * (-dist2 / (2.0 * sigma * sigma)).exp();
                let a = d.y.atan2(d.x);
                tx += wgt * (2.0 * a).cos();
                ty += wgt * (2.0 * a).sin();
                wsum += wgt;
            }
            let i = row * fw + col;
            if wsum <= 0.0 {
                continue;
            }
            let a = 0.5 * ty.atan2(tx);
            let mut dir = Vector2::new(a.cos(), a.sin());
            // Sign: agree with the direction towards the VVP when it is above the image
            // (looking up) and away from it otherwise; the image-up prior picks −y.
            let model_dir = match up_in_camera {
                Some(u) => {
                    let m = (p - c) / focal_px.unwrap_or(1.0);
                    Vector2::new(u.x - u.z * m.x, u.y - u.z * m.y)
                }
                None => Vector2::new(0.0, -1.0),
            };
            if dir.dot(&model_dir) < 0.0 {
                dir = -dir;
            }
            let kappa = (tx * tx + ty * ty).sqrt() / wsum;
            up[i] = [dir.x as f32, dir.y as f32];
            up_c[i] = (kappa.powi(4) * (1.0 - (-wsum / w0.max(1e-9)).exp())) as f32;
            if let (Some(f), Some(u)) = (focal_px, up_in_camera) {
                let b = Vector3::new((p.x - c.x) / f, (p.y - c.y) / f, 1.0).normalize();
                lat[i] = b.dot(&u).clamp(-1.0, 1.0).asin() as f32;
                lat_c[i] = cfg.latitude_confidence;
            }
        }
    }
    Ok(ClassicalFields {
        observation: FieldObservation {
            stamp_ns: 0,
            image_width: img.width as u32,
            image_height: img.height as u32,
            fields: PerspectiveFields {
                width: fw,
                height: fh,
                up,
                latitude: lat,
                up_confidence: up_c,
                latitude_confidence: lat_c,
            },
            gravity_prior: None,
            effective_samples: Some(vert.len().max(1) as f64),
        },
        segments: segs,
        vertical_vp: Vector3::new(v.x * scale + c.x * v.z, v.y * scale + c.y * v.z, v.z),
        horizontal_vps: hvps
            .iter()
            .map(|hv| Vector3::new(hv.x * scale + c.x * hv.z, hv.y * scale + c.y * hv.z, hv.z))
            .collect(),
        focal_px,
        up_in_camera,
    })
}
