//! Training-free perspective fields from a grey image (spec §6.1, §6.2):
//!
//! 1. line segments by an LSD-style detector (gradient level-line region growing, density
//!    refinement, a-contrario validation with NFA < 10^ε; [`ClassicalConfig::nfa_log_epsilon`]);
//! 2. up to [`ClassicalConfig::max_vanishing_points`] vanishing points by sequential RANSAC;
//! 3. a Manhattan frame from the pair of vanishing points whose orthogonality gives the focal
//!    length with the largest support (the third, predicted direction counts its own segments);
//! 4. a joint refinement of the frame rotation, the focal length and (distorted models) the
//!    distortion over all inlier segments, by LM on the distance of each segment's undistorted
//!    end point to the line joining its midpoint to its vanishing point. For a distorted model
//!    the vanishing points are then re-detected on segments undistorted with the new estimate
//!    (the alternation of §6.2, [`ClassicalConfig::alternations`] rounds);
//! 5. the vertical axis: the Manhattan axis closest to the IMU gravity when one is given,
//!    else the one closest to the camera's −y axis (image up), never farther than
//!    [`ClassicalConfig::max_tilt_rad`] from it;
//! 6. dense fields: the latitude and (by default) the up field rendered from the estimate with
//!    the exact model, with confidences from the local density of supporting segments, or the
//!    non-parametric up field of §6.1 step 7 ([`UpFieldMode::Segments`]).
//!
//! A frame whose lines do not determine the focal length (fewer than two finite vanishing
//! points) yields an up field only (zero latitude confidence), using a focal hint if given.
//!
//! What the lines leave open goes with the fields as σ floors of the observation
//! ([`FieldObservation::gravity_sigma_floor`], [`FieldObservation::focal_sigma_floor`]): the
//! spread of the other Manhattan hypotheses that compete for the vertical (refined on all
//! segments, weighted by the support they do not share with the chosen one), the segment fit's
//! own σ of the vertical, and a delete-one-region jackknife of the vertical vanishing point.
//! A view dominated by a striped poster is then reported unsure instead of confidently wrong.
mod lsd;

use calib_core::camera::{Camera, CameraModel, field_at};
use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, Vector2, Vector3};
use rand::Rng;

use crate::{Error, FieldModel, FieldObservation, PerspectiveFields, camera_of};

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

/// Which up field the extractor outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UpFieldMode {
    /// The exact model field of the estimated (f, k, up), confidence from the segment density
    /// (default; falls back to `Segments` when the focal length is unknown).
    Model,
    /// Non-parametric: doubled-angle kernel regression of the vertical segments (spec §6.1.7).
    Segments,
}

/// Settings of the extraction.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassicalConfig {
    /// Minimum gradient magnitude of a segment pixel, grey levels per pixel (LSD: 2/sin τ).
    pub min_gradient: f64,
    /// Level-line angle tolerance τ of region growing, radians (LSD: 22.5°).
    pub angle_tolerance_rad: f64,
    /// A segment is kept when log10(NFA) < this (LSD: 0, i.e. NFA < 1).
    pub nfa_log_epsilon: f64,
    /// Minimum density of aligned pixels in a segment's rectangle (LSD: 0.7).
    pub min_density: f64,
    /// Keep segments longer than this fraction of the image diagonal (spec: 2 %).
    pub min_length_fraction: f64,
    /// Largest angle between the chosen up direction and image up (camera −y) without an IMU
    /// hint, radians (|roll|, |pitch| <= 45° gives at most 60°).
    pub max_tilt_rad: f64,
    /// Inlier angle of a segment to a vanishing point, radians (spec: 1.5°).
    pub inlier_angle_rad: f64,
    /// RANSAC hypotheses per vanishing point.
    pub ransac_iterations: usize,
    /// A vanishing point must explain this fraction of the total segment length.
    pub min_inlier_fraction: f64,
    /// Vanishing points searched (sequential RANSAC).
    pub max_vanishing_points: usize,
    /// Vertical fields of view a focal length from orthogonality may imply, degrees.
    pub vfov_range_deg: (f64, f64),
    /// Camera model of the refinement and the rendered fields.
    pub model: FieldModel,
    /// Estimate the distortion parameter per frame (ignored for the pinhole).
    pub estimate_distortion: bool,
    /// σ of the weak prior that keeps a frame's distortion near the hint (or 0).
    pub distortion_prior_sigma: f64,
    /// Rounds of "undistort segments, re-detect vanishing points, refine" (spec §6.2 a), at
    /// most.
    pub alternations: usize,
    /// The alternation stops early once a round's distortion differs from the one its
    /// segments were undistorted with by less than this (normalised units; 0.001 moves the
    /// corner of a 640x480, 60° image by about half a pixel).
    pub alternation_tolerance: f64,
    /// Field resolution (the image is divided by this integer factor).
    pub field_scale: usize,
    /// Width of the density / up-field kernel as a fraction of max(W, H) (spec: 5–8 %).
    pub kernel_fraction: f64,
    /// Confidence of the rendered latitude field (spec: 0.2).
    pub latitude_confidence: f32,
    /// Up field output.
    pub up_field: UpFieldMode,
    /// A frame whose own focal length has a relative σ above this (Manhattan refinement) does
    /// not determine it: its latitude confidence is zero (up field only).
    pub max_focal_rel_sigma: f64,
    /// Relative focal σ at which the latitude gets the full `latitude_confidence`; a less
    /// certain frame gets `latitude_confidence · (ref / σ)²`, so its focal evidence in the
    /// field solver follows its line geometry.
    pub focal_rel_sigma_ref: f64,
    /// Floor of a frame's relative focal σ announced to the streaming gate
    /// ([`FieldObservation::intrinsics_sigma_floor`]): model errors the segment fit cannot see.
    pub focal_rel_sigma_floor: f64,
    /// Same for the distortion parameter.
    pub distortion_sigma_floor: f64,
    /// Principal point; `None`: image centre.
    pub principal_point: Option<[f64; 2]>,
}

impl Default for ClassicalConfig {
    fn default() -> Self {
        Self {
            min_gradient: 2.0 / 22.5f64.to_radians().sin(),
            angle_tolerance_rad: 22.5f64.to_radians(),
            nfa_log_epsilon: 0.0,
            min_density: 0.7,
            min_length_fraction: 0.02,
            max_tilt_rad: 65f64.to_radians(),
            inlier_angle_rad: 1.5f64.to_radians(),
            ransac_iterations: 300,
            min_inlier_fraction: 0.05,
            max_vanishing_points: 4,
            vfov_range_deg: (10.0, 150.0),
            model: FieldModel::Pinhole,
            estimate_distortion: false,
            distortion_prior_sigma: 0.15,
            alternations: 3,
            alternation_tolerance: 1e-3,
            field_scale: 4,
            kernel_fraction: 0.06,
            latitude_confidence: 0.2,
            up_field: UpFieldMode::Model,
            max_focal_rel_sigma: 0.03,
            focal_rel_sigma_ref: 0.005,
            focal_rel_sigma_floor: 0.02,
            distortion_sigma_floor: 0.05,
            principal_point: None,
        }
    }
}

/// Side information for one frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ExtractionHint {
    /// Gravity direction in the optical frame (e.g. a still IMU): picks the vertical axis.
    pub gravity_in_camera: Option<nalgebra::Vector3<f64>>,
    /// Current focal length (e.g. from the running calibration), pixels: used to undistort
    /// and when the frame's own lines do not determine the focal length.
    pub focal_px: Option<f64>,
    /// Current distortion parameter of [`ClassicalConfig::model`] (start of the alternation).
    pub distortion: Option<f64>,
}

/// Result of the extraction.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassicalFields {
    /// The fields, ready for [`crate::Calibrator::push`] (with `effective_samples` set to
    /// the number of segments supporting the Manhattan frame).
    pub observation: FieldObservation,
    /// Segments found (image coordinates, as detected).
    pub segments: Vec<Segment>,
    /// Vertical vanishing point (homogeneous, undistorted pixels).
    pub vertical_vp: Vector3<f64>,
    /// Horizontal vanishing points (homogeneous, undistorted pixels).
    pub horizontal_vps: Vec<Vector3<f64>>,
    /// Focal length of this frame, pixels (`None` when its lines do not determine it and no
    /// hint was given).
    pub focal_px: Option<f64>,
    /// Whether `focal_px` comes from this frame's own lines (orthogonal vanishing points).
    pub focal_from_frame: bool,
    /// Distortion parameter used / estimated (0 for the pinhole).
    pub distortion: f64,
    /// Up direction in the camera frame (needs the focal length).
    pub up_in_camera: Option<Vector3<f64>>,
    /// Segments per Manhattan axis (vertical first).
    pub axis_segments: [usize; 3],
    /// RMS distance of the inlier segments' end points to their vanishing-point lines, px.
    pub rms_px: f64,
    /// Relative σ of the frame's own focal length (Gauss–Newton covariance of the Manhattan
    /// refinement; infinite when the frame does not determine it).
    pub focal_rel_sigma: f64,
    /// Spread of the up direction over the readings that compete for the vertical (see
    /// [`ClassicalFields::alternatives`]), radians; 0 when none does. The observation's
    /// gravity σ floor ([`FieldObservation::gravity_sigma_floor`]) is the largest of this, the
    /// segment fit's own σ and a jackknife over image regions of the vertical segments.
    pub up_ambiguity_rad: f64,
    /// Spread of log f over the same readings; the observation's focal σ floor
    /// ([`FieldObservation::focal_sigma_floor`]).
    pub focal_ambiguity: f64,
    /// The other Manhattan hypotheses of the frame's vanishing points, best supported first.
    pub alternatives: Vec<Alternative>,
}

/// A vanishing point (unit homogeneous, centred scaled coordinates) and its support.
#[derive(Debug, Clone)]
struct Vp {
    v: Vector3<f64>,
    inliers: Vec<usize>,
    length: f64,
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
    let d = (s.p1 - s.p0) / s.length().max(1e-300);
    let to = Vector2::new(v.x - m.x * v.z, v.y - m.y * v.z);
    let n = to.norm();
    if n < 1e-300 {
        return 0.0;
    }
    (d.dot(&to) / n).abs().min(1.0).acos()
}

/// Midpoint (centred, scaled) and unit direction of a segment, for [`vp_cos`].
#[derive(Debug, Clone, Copy)]
struct SegGeom {
    m: Vector2<f64>,
    d: Vector2<f64>,
}

impl SegGeom {
    fn new(s: &Segment, c: &Vector2<f64>, scale: f64) -> Self {
        Self { m: ((s.p0 + s.p1) / 2.0 - c) / scale, d: (s.p1 - s.p0) / s.length().max(1e-300) }
    }
}

/// |cos| of the angle of [`vp_angle`] (1 when the segment points at the VP).
fn vp_cos(g: &SegGeom, v: &Vector3<f64>) -> f64 {
    let (tx, ty) = (v.x - g.m.x * v.z, v.y - g.m.y * v.z);
    let n2 = tx * tx + ty * ty;
    if n2 < 1e-300 {
        return 1.0;
    }
    (g.d.x * tx + g.d.y * ty).abs() / n2.sqrt()
}

/// Weighted least-squares VP: smallest eigenvector of Σ w l lᵀ.
fn refine_vp(lines: &[(Vector3<f64>, f64)]) -> Vector3<f64> {
    let mut m = Matrix3::zeros();
    for (l, w) in lines {
        m += l * l.transpose() * *w;
    }
    let e = nalgebra::SymmetricEigen::new(m);
    e.eigenvectors.column(e.eigenvalues.imin()).into_owned()
}

/// Sequential RANSAC over `segs` (undistorted, pixels).
fn detect_vps<R: Rng + ?Sized>(
    segs: &[Segment],
    c: &Vector2<f64>,
    scale: f64,
    cfg: &ClassicalConfig,
    rng: &mut R,
) -> Vec<Vp> {
    let lines: Vec<Vector3<f64>> = segs.iter().map(|s| line_of(s, c, scale)).collect();
    let lens: Vec<f64> = segs.iter().map(Segment::length).collect();
    let geo: Vec<SegGeom> = segs.iter().map(|s| SegGeom::new(s, c, scale)).collect();
    let cos_thr = cfg.inlier_angle_rad.cos();
    let total: f64 = lens.iter().sum();
    let mut pool: Vec<usize> = (0..segs.len()).collect();
    let mut out: Vec<Vp> = Vec::new();
    while out.len() < cfg.max_vanishing_points && pool.len() >= 3 {
        // Sample pairs with probability proportional to length (long segments are accurate).
        let cum: Vec<f64> = pool
            .iter()
            .scan(0.0, |acc, &i| {
                *acc += lens[i];
                Some(*acc)
            })
            .collect();
        let tot = *cum.last().unwrap_or(&0.0);
        let pick = |rng: &mut R| {
            let t = rng.random::<f64>() * tot;
            pool[cum.partition_point(|&x| x < t).min(pool.len() - 1)]
        };
        let mut best: Option<(Vector3<f64>, f64)> = None;
        for _ in 0..cfg.ransac_iterations {
            let (a, b) = (pick(rng), pick(rng));
            if a == b {
                continue;
            }
            let v = lines[a].cross(&lines[b]);
            let n = v.norm();
            if n < 1e-12 {
                continue;
            }
            let v = v / n;
            let score: f64 = pool.iter().filter(|&&i| vp_cos(&geo[i], &v) > cos_thr).map(|&i| lens[i]).sum();
            if best.as_ref().is_none_or(|b| score > b.1) {
                best = Some((v, score));
            }
        }
        let Some((mut v, _)) = best else { break };
        let mut inl: Vec<usize> = Vec::new();
        for _ in 0..2 {
            inl = pool.iter().copied().filter(|&i| vp_cos(&geo[i], &v) > cos_thr).collect();
            if inl.len() >= 2 {
                let l: Vec<(Vector3<f64>, f64)> = inl.iter().map(|&i| (lines[i], lens[i])).collect();
                v = refine_vp(&l);
            }
        }
        let length: f64 = inl.iter().map(|&i| lens[i]).sum();
        if inl.len() < 3 || length < cfg.min_inlier_fraction * total {
            break;
        }
        pool.retain(|i| !inl.contains(i));
        out.push(Vp { v, inliers: inl, length });
    }
    out
}

/// A Manhattan frame: columns are the camera-frame directions of three orthogonal axes.
#[derive(Debug, Clone, Copy)]
struct Frame {
    r: Matrix3<f64>,
    f: f64,
}

/// VP of direction `d` in centred scaled homogeneous coordinates at scaled focal `fs`.
fn vp_of(d: &Vector3<f64>, fs: f64) -> Vector3<f64> {
    Vector3::new(fs * d.x, fs * d.y, d.z)
}

fn dir_of(v: &Vector3<f64>, fs: f64) -> Vector3<f64> {
    Vector3::new(v.x / fs, v.y / fs, v.z).normalize()
}

/// A Manhattan hypothesis.
#[derive(Debug, Clone, Copy)]
struct Hypothesis {
    frame: Frame,
    /// Whether its focal length comes from its own vanishing points.
    own: bool,
    /// Support: segment length of its two vanishing points and of the predicted third axis,
    /// halved for hint-only frames.
    score: f64,
    /// The two vanishing points it pairs (indices into the detected list; one for a
    /// single-direction frame) with their segment length.
    pair: [Option<(usize, f64)>; 2],
}

impl Hypothesis {
    /// Support not shared with `other`: the score without the vanishing points both pair.
    fn support_beyond(&self, other: &Hypothesis) -> f64 {
        let shared: f64 = self
            .pair
            .iter()
            .flatten()
            .filter(|(i, _)| other.pair.iter().flatten().any(|(j, _)| i == j))
            .map(|(_, l)| l)
            .sum();
        self.score - shared * if self.own { 1.0 } else { 0.5 }
    }
}

/// Manhattan frames from pairs of VPs (orthogonality gives f) or from a known focal, best
/// supported first.
fn manhattan_hypotheses(
    vps: &[Vp],
    segs: &[Segment],
    c: &Vector2<f64>,
    scale: f64,
    cfg: &ClassicalConfig,
    f_range: (f64, f64),
    f_known: Option<f64>,
) -> Vec<Hypothesis> {
    let lens: Vec<f64> = segs.iter().map(Segment::length).collect();
    let support_of = |d: &Vector3<f64>, fs: f64, exclude: &[&Vp]| -> f64 {
        let v = vp_of(d, fs);
        (0..segs.len())
            .filter(|i| !exclude.iter().any(|e| e.inliers.contains(i)))
            .filter(|&i| vp_angle(&segs[i], &v, c, scale) < cfg.inlier_angle_rad)
            .map(|i| lens[i])
            .sum()
    };
    // Texture families (see [`is_texture`]) take no part in a Manhattan frame.
    let vps: Vec<(usize, &Vp)> = vps.iter().enumerate().filter(|(_, vp)| !is_texture(segs, vp, scale)).collect();
    let mut all: Vec<Hypothesis> = Vec::new();
    for i in 0..vps.len() {
        for j in (i + 1)..vps.len() {
            let ((ia, va), (ib, vb)) = (vps[i], vps[j]);
            let (a, b) = (va.v, vb.v);
            let den = a.z * b.z;
            let f2 = -(a.x * b.x + a.y * b.y) / den;
            let (fs, own) = if den.abs() > 1e-12 && f2.is_finite() && f2 > 0.0 {
                let f = f2.sqrt() * scale;
                if f < f_range.0 || f > f_range.1 {
                    continue;
                }
                (f2.sqrt(), true)
            } else if let Some(fk) = f_known {
                (fk / scale, false)
            } else {
                continue;
            };
            let (da, db) = (dir_of(&a, fs), dir_of(&b, fs));
            if !own && da.dot(&db).abs() > 5f64.to_radians().sin() {
                continue;
            }
            let db = (db - da * da.dot(&db)).normalize();
            let dc = da.cross(&db);
            let score = va.length + vb.length + support_of(&dc, fs, &[va, vb]);
            // Frames with the focal from this frame's lines win over hint-only frames.
            let score = if own { score } else { score * 0.5 };
            all.push(Hypothesis {
                frame: Frame { r: Matrix3::from_columns(&[da, db, dc]), f: fs * scale },
                own,
                score,
                pair: [Some((ia, va.length)), Some((ib, vb.length))],
            });
        }
    }
    if all.is_empty()
        && let (Some(fk), Some(&(iv, vp))) = (f_known, vps.first())
    {
        // One direction only: complete it with any orthogonal pair (only its axis is used).
        let fs = fk / scale;
        let da = dir_of(&vp.v, fs);
        let t = if da.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
        let db = (t - da * da.dot(&t)).normalize();
        all.push(Hypothesis {
            frame: Frame { r: Matrix3::from_columns(&[da, db, da.cross(&db)]), f: fk },
            own: false,
            score: vp.length,
            pair: [Some((iv, vp.length)), None],
        });
    }
    all.sort_by(|a, b| b.score.total_cmp(&a.score));
    all
}

/// Smallest RMS spread of a vanishing point's segment end points about their centroid, as a
/// fraction of the larger image side, for the family to count as scene structure.
const MIN_VP_SPREAD: f64 = 0.1;

/// Whether a vanishing point's segments all lie in one small patch (the stripes of one poster,
/// the slats of one blind): a texture, not a direction of the scene's structure. Such a family
/// is often along no Manhattan axis; taken for one it gives a precise but wrong frame (rendered
/// corridor side-wall views: the stripes of a small tilted poster taken for the vertical, 20
/// degrees off with a reported 1.2; paired with the vertical, f +256 % with a reported 2.6 %).
fn is_texture(segs: &[Segment], vp: &Vp, scale: f64) -> bool {
    endpoint_spread(segs, &vp.inliers) < MIN_VP_SPREAD * scale
}

/// RMS distance of the end points of `segs[idx]` from their centroid, pixels.
fn endpoint_spread(segs: &[Segment], idx: &[usize]) -> f64 {
    if idx.is_empty() {
        return 0.0;
    }
    let pts = idx.iter().flat_map(|&i| [segs[i].p0, segs[i].p1]);
    let n = 2.0 * idx.len() as f64;
    let mean = pts.clone().fold(Vector2::zeros(), |a, p| a + p) / n;
    (pts.map(|p| (p - mean).norm_squared()).sum::<f64>() / n).sqrt()
}

/// Undistorted pixel (pinhole-equivalent at focal `f`) of a distorted pixel.
fn undistort(cam: Option<&Camera>, p: &Vector2<f64>, c: &Vector2<f64>, f: f64) -> Option<Vector2<f64>> {
    let Some(cam) = cam else { return Some(*p) };
    let x = cam.lift(p)?;
    (x.z > 1e-6).then(|| c + Vector2::new(x.x / x.z, x.y / x.z) * f)
}

/// Huber threshold of the Manhattan refinement, pixels.
const MANHATTAN_HUBER_PX: f64 = 1.0;
/// Segments within this multiple of the inlier angle are assigned to an axis.
const ASSIGN_FACTOR: f64 = 2.0;

struct Refined {
    frame: Frame,
    k: f64,
    assign: Vec<Option<usize>>,
    rms: f64,
    /// σ of log f from the Gauss–Newton covariance (residual variance estimated, segments
    /// independent).
    sigma_log_f: f64,
    /// Same for the distortion parameter (infinite when it is not estimated).
    sigma_k: f64,
    /// Covariance of the frame's rotation (left increment, radians²; residual variance
    /// estimated, segments independent); `None` when the fit is singular.
    cov_rot: Option<Matrix3<f64>>,
    /// Variance inflation for correlated segments: assigned segments per distinct scene line
    /// (see [`lines_per_segment`]).
    line_inflation: f64,
}

/// Residuals (px) of every assigned segment for rotation increment `w`, log-focal `l`, `k`.
#[allow(clippy::too_many_arguments)]
fn manhattan_residuals(
    raw: &[Segment],
    assign: &[Option<usize>],
    r0: &Matrix3<f64>,
    x: &[f64],
    model: FieldModel,
    free_k: bool,
    k_fixed: f64,
    c: &Vector2<f64>,
) -> Option<Vec<f64>> {
    let r = Rotation3::from_scaled_axis(Vector3::new(x[0], x[1], x[2])).into_inner() * r0;
    let f = x[3].exp();
    let k = if free_k { x[4] } else { k_fixed };
    let cam =
        if model == FieldModel::Pinhole || k == 0.0 { None } else { Some(camera_of(model, f, k, [c.x, c.y]).ok()?) };
    let mut out = Vec::with_capacity(assign.len());
    for (s, a) in raw.iter().zip(assign) {
        let Some(a) = *a else { continue };
        let d = r.column(a).into_owned();
        let vp = Vector3::new(f * d.x + c.x * d.z, f * d.y + c.y * d.z, d.z);
        let (Some(q0), Some(q1)) = (undistort(cam.as_ref(), &s.p0, c, f), undistort(cam.as_ref(), &s.p1, c, f)) else {
            out.push(0.0);
            continue;
        };
        let m = (q0 + q1) / 2.0;
        let l = Vector3::new(m.x, m.y, 1.0).cross(&vp);
        let n = l.xy().norm();
        out.push(if n > 1e-12 { (l.x * q1.x + l.y * q1.y + l.z) / n } else { 0.0 });
    }
    Some(out)
}

fn assign_axes(
    raw: &[Segment],
    fr: &Frame,
    k: f64,
    model: FieldModel,
    c: &Vector2<f64>,
    scale: f64,
    thr: f64,
) -> Vec<Option<usize>> {
    let cam = cam_for_undistort(model, fr.f, k, [c.x, c.y]);
    let fs = fr.f / scale;
    let vps: Vec<Vector3<f64>> = (0..3).map(|a| vp_of(&fr.r.column(a).into_owned(), fs)).collect();
    raw.iter()
        .map(|s| {
            let (q0, q1) = (undistort(cam.as_ref(), &s.p0, c, fr.f)?, undistort(cam.as_ref(), &s.p1, c, fr.f)?);
            let u = Segment { p0: q0, p1: q1 };
            let (a, ang) = vps
                .iter()
                .enumerate()
                .map(|(a, v)| (a, vp_angle(&u, v, c, scale)))
                .min_by(|x, y| x.1.total_cmp(&y.1))?;
            (ang < thr).then_some(a)
        })
        .collect()
}

/// LM over (rotation, log f, k) of the Manhattan frame on the raw segments.
#[allow(clippy::too_many_arguments)]
fn refine_frame(
    raw: &[Segment],
    fr: Frame,
    k0: f64,
    k_prior: (f64, f64),
    model: FieldModel,
    free_f: bool,
    free_k: bool,
    c: &Vector2<f64>,
    scale: f64,
    cfg: &ClassicalConfig,
) -> Refined {
    let (kmin, kmax) = model.distortion_range();
    let mut fr = fr;
    let mut k = k0;
    let mut assign = assign_axes(raw, &fr, k, model, c, scale, ASSIGN_FACTOR * cfg.inlier_angle_rad);
    let np = if free_k { 5 } else { 4 };
    let mut rms = f64::NAN;
    let mut sigma_log_f = f64::INFINITY;
    let mut sigma_k = f64::INFINITY;
    let mut line_inflation = 1.0;
    let mut cov_rot = None;
    for _pass in 0..2 {
        let mut x = vec![0.0, 0.0, 0.0, fr.f.ln(), k];
        x.truncate(np);
        let cost_of = |x: &[f64]| -> Option<(f64, Vec<f64>)> {
            let r = manhattan_residuals(raw, &assign, &fr.r, x, model, free_k, k, c)?;
            let mut cost: f64 = r
                .iter()
                .map(|&e| {
                    let a = e.abs();
                    if a <= MANHATTAN_HUBER_PX {
                        a * a
                    } else {
                        2.0 * MANHATTAN_HUBER_PX * a - MANHATTAN_HUBER_PX.powi(2)
                    }
                })
                .sum();
            if free_k {
                cost += ((x[4] - k_prior.0) / k_prior.1).powi(2);
            }
            Some((cost, r))
        };
        let Some((mut cost, mut res)) = cost_of(&x) else { break };
        let mut lambda = 1e-3;
        let mut last_h: Option<DMatrix<f64>> = None;
        for _ in 0..15 {
            let m = res.len();
            if m < np + 2 {
                break;
            }
            let mut jac = DMatrix::<f64>::zeros(m, np);
            let mut ok = true;
            for p in 0..np {
                let h = if p == 4 { 1e-6 } else { 1e-7 };
                let mut xp = x.clone();
                let mut xm = x.clone();
                xp[p] += h;
                xm[p] -= h;
                let (Some((_, rp)), Some((_, rm))) = (cost_of(&xp), cost_of(&xm)) else {
                    ok = false;
                    break;
                };
                for i in 0..m {
                    jac[(i, p)] = (rp[i] - rm[i]) / (2.0 * h);
                }
            }
            if !ok || !free_f {
                for i in 0..m {
                    jac[(i, 3)] = if free_f { jac[(i, 3)] } else { 0.0 };
                }
                if !ok {
                    break;
                }
            }
            let w: Vec<f64> = res
                .iter()
                .map(|e| if e.abs() <= MANHATTAN_HUBER_PX { 1.0 } else { MANHATTAN_HUBER_PX / e.abs() })
                .collect();
            let mut hm = DMatrix::<f64>::zeros(np, np);
            let mut g = DVector::<f64>::zeros(np);
            for i in 0..m {
                let row = jac.row(i);
                hm += row.transpose() * row * w[i];
                g += row.transpose() * (res[i] * w[i]);
            }
            if free_k {
                let ik = 1.0 / (k_prior.1 * k_prior.1);
                hm[(4, 4)] += ik;
                g[4] += (x[4] - k_prior.0) * ik;
            }
            if !free_f {
                hm[(3, 3)] = 1.0;
                g[3] = 0.0;
            }
            last_h = Some(hm.clone());
            let mut improved = false;
            for _ in 0..6 {
                let mut a = hm.clone();
                for d in 0..np {
                    a[(d, d)] += lambda * hm[(d, d)].max(1e-9);
                }
                let Some(step) = a.cholesky().map(|ch| ch.solve(&(-&g))) else {
                    lambda *= 10.0;
                    continue;
                };
                let mut xn: Vec<f64> = x.iter().zip(step.iter()).map(|(a, b)| a + b).collect();
                if free_k {
                    xn[4] = xn[4].clamp(kmin, kmax);
                }
                if let Some((cn, rn)) = cost_of(&xn)
                    && cn < cost
                {
                    let rel = (cost - cn) / cost.max(1e-300);
                    x = xn;
                    cost = cn;
                    res = rn;
                    lambda = (lambda / 10.0).max(1e-9);
                    improved = rel > 1e-10;
                    break;
                }
                lambda *= 10.0;
            }
            if !improved {
                break;
            }
        }
        fr =
            Frame { r: Rotation3::from_scaled_axis(Vector3::new(x[0], x[1], x[2])).into_inner() * fr.r, f: x[3].exp() };
        // Re-orthonormalise (numerical drift).
        let svd = fr.r.svd(true, true);
        if let (Some(u), Some(vt)) = (svd.u, svd.v_t) {
            fr.r = u * vt;
        }
        if free_k {
            k = x[4];
        }
        rms = (res.iter().map(|e| e * e).sum::<f64>() / res.len().max(1) as f64).sqrt();
        let dof = (res.len() as f64 - np as f64).max(1.0);
        let s2 = cost / dof;
        // The residuals of segments on one scene line (a facade edge or a board line broken
        // into pieces) share that line's error: the independent observations are the lines.
        line_inflation = 1.0 / lines_per_segment(raw, &assign, &fr, k, model, c).max(1e-3);
        let hi = last_h.and_then(|h| h.try_inverse());
        sigma_log_f = match (free_f, &hi) {
            (true, Some(hi)) => (hi[(3, 3)].max(0.0) * s2.max(1e-12)).sqrt(),
            _ => f64::INFINITY,
        };
        sigma_k = match (free_k, &hi) {
            (true, Some(hi)) => (hi[(4, 4)].max(0.0) * s2.max(1e-12)).sqrt(),
            _ => f64::INFINITY,
        };
        cov_rot = hi.as_ref().map(|hi| Matrix3::from_fn(|r, c| hi[(r, c)] * s2.max(1e-12)));
        assign = assign_axes(raw, &fr, k, model, c, scale, ASSIGN_FACTOR * cfg.inlier_angle_rad);
    }
    Refined { frame: fr, k, assign, rms, sigma_log_f, sigma_k, cov_rot, line_inflation }
}

/// Distinct scene lines per assigned segment (0..1]: segments of one axis whose undistorted
/// midpoints lie within 1.5 px of the line joining another's midpoint to the vanishing point,
/// and whose direction agrees within 1°, count as one line.
fn lines_per_segment(
    raw: &[Segment],
    assign: &[Option<usize>],
    fr: &Frame,
    k: f64,
    model: FieldModel,
    c: &Vector2<f64>,
) -> f64 {
    let cam = cam_for_undistort(model, fr.f, k, [c.x, c.y]);
    let mut lines: Vec<(usize, Vector3<f64>)> = Vec::new();
    let mut n = 0usize;
    for (s, a) in raw.iter().zip(assign) {
        let Some(a) = *a else { continue };
        let (Some(q0), Some(q1)) = (undistort(cam.as_ref(), &s.p0, c, fr.f), undistort(cam.as_ref(), &s.p1, c, fr.f))
        else {
            continue;
        };
        n += 1;
        let m = (q0 + q1) / 2.0;
        let d = fr.r.column(a).into_owned();
        let vp = Vector3::new(fr.f * d.x + c.x * d.z, fr.f * d.y + c.y * d.z, d.z);
        let l = Vector3::new(m.x, m.y, 1.0).cross(&vp);
        let nl = l.xy().norm();
        if nl < 1e-12 {
            continue;
        }
        let l = l / nl;
        let same = lines.iter().any(|(b, r)| {
            *b == a && (r.x * m.x + r.y * m.y + r.z).abs() < 1.5 && r.xy().dot(&l.xy()).abs() > 1f64.to_radians().cos()
        });
        if !same {
            lines.push((a, l));
        }
    }
    if n == 0 { 1.0 } else { lines.len() as f64 / n as f64 }
}

/// Gaussian blur (peak-1 normalisation, i.e. `Σ src·exp(−d²/2σ²)`) of a `w x h` grid,
/// approximated by three box passes per axis (O(1) per cell).
fn blur(src: &[f64], w: usize, h: usize, sigma: f64) -> Vec<f64> {
    // Box width for three passes: σ² = 3 (r² + r) / 3 ... with width 2r+1: σ² ≈ (width² − 1)/4.
    let r = (((4.0 * sigma * sigma + 1.0).sqrt() - 1.0) / 2.0).round().max(1.0) as usize;
    let width = (2 * r + 1) as f64;
    let norm = 2.0 * std::f64::consts::PI * sigma * sigma / (width * width).powi(3);
    let mut a = src.to_vec();
    let mut b = vec![0.0; w * h];
    let pass = |src: &[f64], dst: &mut [f64], n: usize, stride: usize, lines: usize, lstride: usize| {
        for l in 0..lines {
            let base = l * lstride;
            let mut acc = 0.0;
            for t in 0..=r.min(n - 1) {
                acc += src[base + t * stride];
            }
            for i in 0..n {
                dst[base + i * stride] = acc;
                if i + r + 1 < n {
                    acc += src[base + (i + r + 1) * stride];
                }
                if i >= r {
                    acc -= src[base + (i - r) * stride];
                }
            }
        }
    };
    for _ in 0..3 {
        pass(&a, &mut b, w, 1, h, w);
        pass(&b, &mut a, h, w, w, 1);
    }
    a.iter_mut().for_each(|v| *v *= norm);
    a
}

/// Accumulate `value · dl` (field pixels) along each segment into the field grid.
fn rasterise(segs: &[&Segment], sf: f64, fw: usize, fh: usize, value: impl Fn(&Segment) -> f64) -> Vec<f64> {
    let mut g = vec![0.0; fw * fh];
    for s in segs {
        let v = value(s);
        let (a, b) = ((s.p0 / sf), (s.p1 / sf));
        let n = ((b - a).norm().ceil() as usize).max(1);
        let dl = (b - a).norm() / n as f64;
        for t in 0..n {
            let p = a + (b - a) * ((t as f64 + 0.5) / n as f64);
            let (x, y) = (p.x.floor(), p.y.floor());
            if x >= 0.0 && y >= 0.0 && (x as usize) < fw && (y as usize) < fh {
                g[y as usize * fw + x as usize] += v * dl;
            }
        }
    }
    g
}

/// Fields of one grey image (no hint).
pub fn extract_fields<R: Rng + ?Sized>(
    img: &GrayImage,
    cfg: &ClassicalConfig,
    rng: &mut R,
) -> Result<ClassicalFields, Error> {
    extract_fields_with(img, cfg, &ExtractionHint::default(), rng)
}

/// Fields of one grey image: segments → vanishing points → Manhattan frame → dense fields.
pub fn extract_fields_with<R: Rng + ?Sized>(
    img: &GrayImage,
    cfg: &ClassicalConfig,
    hint: &ExtractionHint,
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
    let min_len = cfg.min_length_fraction * (w * w + h * h).sqrt();
    let prm = lsd::LsdParams {
        min_gradient: cfg.min_gradient,
        angle_tolerance: cfg.angle_tolerance_rad,
        log_eps: cfg.nfa_log_epsilon,
        min_density: cfg.min_density,
        min_length: min_len,
    };
    let segs = lsd::detect(img, &prm);
    const MIN_SEGMENTS: usize = 4;
    if segs.len() < MIN_SEGMENTS {
        return Err(Error::TooFewSegments { found: segs.len(), min: MIN_SEGMENTS, min_length_px: min_len });
    }
    let pp = cfg.principal_point.unwrap_or([(w - 1.0) / 2.0, (h - 1.0) / 2.0]);
    let c = Vector2::new(pp[0], pp[1]);
    let scale = w.max(h);
    let f_of = |deg: f64| h / 2.0 / (deg.to_radians() / 2.0).tan();
    let f_range = (f_of(cfg.vfov_range_deg.1), f_of(cfg.vfov_range_deg.0));
    let distorted = cfg.model != FieldModel::Pinhole;
    let free_k = distorted && cfg.estimate_distortion;
    let k_prior = (hint.distortion.unwrap_or(0.0), cfg.distortion_prior_sigma.max(1e-6));
    let k0 = if distorted { hint.distortion.unwrap_or(0.0) } else { 0.0 };
    // Starts of the alternation: the hint (or no distortion) and, for a free distortion without
    // a hint, two barrel-distortion guesses at a nominal 60° vfov focal length: straight-line
    // RANSAC on strongly curved segments (e.g. division λ = −0.25) can otherwise lock onto a
    // wrong frame or find no vertical vanishing point. The start whose refined frame assigns
    // the most segment length wins.
    let mut starts = vec![(k0, hint.focal_px)];
    if free_k && hint.distortion.is_none() {
        let f_nom = hint.focal_px.unwrap_or(h / 2.0 / 30f64.to_radians().tan());
        for &g in barrel_guesses(cfg.model) {
            starts.push((g, Some(f_nom)));
        }
    }
    let mut found: Option<(Refined, bool, Vec<Hypothesis>)> = None;
    let mut last_vps: Vec<Vp> = Vec::new();
    let mut best_support = f64::NEG_INFINITY;
    for (k_start, f_start) in starts {
        let (res, vps) = alternate(&segs, &c, scale, pp, cfg, hint, f_range, k_prior, free_k, k_start, f_start, rng)?;
        if let Some((rf, own, hyps)) = res {
            let support: f64 =
                segs.iter().zip(&rf.assign).filter(|(_, a)| a.is_some()).map(|(s, _)| s.length()).sum::<f64>()
                    * if own { 1.0 } else { 0.5 };
            if support > best_support {
                best_support = support;
                found = Some((rf, own, hyps));
                last_vps = vps;
            }
        } else if found.is_none() {
            last_vps = vps;
        }
    }
    let s = cfg.field_scale.max(1);
    let (fw, fh) = (img.width / s, img.height / s);
    let n = fw * fh;
    let sf = s as f64;
    let sigma = cfg.kernel_fraction * scale / sf;
    let Some((rf, own, hyps)) = found else {
        // No Manhattan frame: an up field from a near-vertical vanishing point, if any.
        return up_only(img, cfg, &segs, &last_vps, &c, scale, hint);
    };
    let cols: Vec<Vector3<f64>> = (0..3).map(|a| rf.frame.r.column(a).into_owned()).collect();
    let (va, up) = vertical_axis(&rf.frame.r, hint);
    let tilt = (-up.y).clamp(-1.0, 1.0).acos();
    if hint.gravity_in_camera.is_none() && tilt > cfg.max_tilt_rad {
        return Err(Error::VerticalTooTilted { tilt_deg: tilt.to_degrees(), max_deg: cfg.max_tilt_rad.to_degrees() });
    }
    let refine_alt = |hyp: &Hypothesis| {
        let free_k_alt = free_k && hyp.own;
        refine_frame(&segs, hyp.frame, rf.k, k_prior, cfg.model, hyp.own, free_k_alt, &c, scale, cfg)
    };
    let alternatives = alternatives(&hyps, &segs, &rf, &up, hint, cfg, refine_alt);
    let (up_ambiguity, focal_ambiguity) = ambiguity(&alternatives, rf.frame.f);
    // The up direction's σ from the segment fit itself (lines, not segments, independent).
    let up_fit_sigma = rf.cov_rot.map_or(0.0, |cr| {
        let x = up.cross_matrix();
        let cu = x * cr * x.transpose() * rf.line_inflation;
        nalgebra::SymmetricEigen::new(cu).eigenvalues.max().max(0.0).sqrt()
    });
    let own = own && rf.sigma_log_f <= cfg.max_focal_rel_sigma;
    let lat_conf = if own {
        cfg.latitude_confidence * ((cfg.focal_rel_sigma_ref / rf.sigma_log_f.max(1e-12)).powi(2)).min(1.0) as f32
    } else {
        0.0
    };
    let f = rf.frame.f;
    let cam = camera_of(cfg.model, f, if distorted { rf.k } else { 0.0 }, pp)?;
    let counts: Vec<usize> = (0..3).map(|a| rf.assign.iter().filter(|x| **x == Some(a)).count()).collect();
    let axis_segments = [counts[va], counts[(va + 1) % 3], counts[(va + 2) % 3]];
    let vert: Vec<&Segment> = segs.iter().zip(&rf.assign).filter(|(_, a)| **a == Some(va)).map(|(s, _)| s).collect();
    let up_jackknife = vertical_jackknife(&vert, cam_for_undistort(cfg.model, f, rf.k, pp).as_ref(), &c, scale, f, img);
    let all_in: Vec<&Segment> = segs.iter().zip(&rf.assign).filter(|(_, a)| a.is_some()).map(|(s, _)| s).collect();
    let mean_len = |v: &[&Segment]| v.iter().map(|s| s.length()).sum::<f64>() / (sf * v.len().max(1) as f64);
    let mut up_f = vec![[0.0f32, -1.0]; n];
    let mut up_c = vec![0.0f32; n];
    let mut lat = vec![0.0f32; n];
    let mut lat_c = vec![0.0f32; n];
    let mode = if vert.is_empty() { UpFieldMode::Model } else { cfg.up_field };
    let (dens, tx, ty, w0) = match mode {
        UpFieldMode::Model => {
            let d = blur(&rasterise(&all_in, sf, fw, fh, |_| 1.0), fw, fh, sigma);
            (d, Vec::new(), Vec::new(), mean_len(&all_in))
        }
        UpFieldMode::Segments => {
            let ang = |s: &Segment| {
                let d = s.p1 - s.p0;
                2.0 * d.y.atan2(d.x)
            };
            let d = blur(&rasterise(&vert, sf, fw, fh, |_| 1.0), fw, fh, sigma);
            let tx = blur(&rasterise(&vert, sf, fw, fh, |s| ang(s).cos()), fw, fh, sigma);
            let ty = blur(&rasterise(&vert, sf, fw, fh, |s| ang(s).sin()), fw, fh, sigma);
            (d, tx, ty, mean_len(&vert))
        }
    };
    for row in 0..fh {
        for col in 0..fw {
            let i = row * fw + col;
            let p = Vector2::new(sf * col as f64 + (sf - 1.0) / 2.0, sf * row as f64 + (sf - 1.0) / 2.0);
            let Some(fs) = field_at(&cam, &p, &up) else { continue };
            lat[i] = fs.latitude as f32;
            lat_c[i] = lat_conf;
            let cover = 1.0 - (-dens[i] / w0.max(1e-9)).exp();
            match mode {
                UpFieldMode::Model => {
                    up_f[i] = [fs.up.x as f32, fs.up.y as f32];
                    up_c[i] = cover as f32;
                }
                UpFieldMode::Segments => {
                    if dens[i] <= 1e-12 {
                        continue;
                    }
                    let a = 0.5 * ty[i].atan2(tx[i]);
                    let mut dir = Vector2::new(a.cos(), a.sin());
                    if dir.dot(&fs.up) < 0.0 {
                        dir = -dir;
                    }
                    let kappa = (tx[i].hypot(ty[i]) / dens[i]).min(1.0);
                    up_f[i] = [dir.x as f32, dir.y as f32];
                    up_c[i] = (kappa.powi(4) * cover) as f32;
                }
            }
        }
    }
    let fs_sc = f / scale;
    let to_px = |v: Vector3<f64>| Vector3::new(v.x * scale + c.x * v.z, v.y * scale + c.y * v.z, v.z);
    let _ = last_vps;
    Ok(ClassicalFields {
        observation: FieldObservation::new(
            img.width as u32,
            img.height as u32,
            PerspectiveFields {
                width: fw,
                height: fh,
                up: up_f,
                latitude: lat,
                up_confidence: up_c,
                latitude_confidence: lat_c,
            },
        )
        // Independent observations: the distinct scene lines, not the segments.
        .with_effective_samples((all_in.len().max(1) as f64 / rf.line_inflation.max(1.0)).max(1.0))
        .with_gravity_sigma_floor(up_ambiguity.max(up_fit_sigma).max(up_jackknife))
        .with_focal_sigma_floor(if own { focal_ambiguity } else { 0.0 })
        .with_intrinsics_sigma_floor([
            (rf.sigma_log_f * rf.line_inflation.sqrt()).max(cfg.focal_rel_sigma_floor),
            if rf.sigma_k.is_finite() {
                (rf.sigma_k * rf.line_inflation.sqrt()).max(cfg.distortion_sigma_floor)
            } else {
                cfg.distortion_sigma_floor
            },
        ]),
        segments: segs,
        vertical_vp: to_px(vp_of(&up, fs_sc)),
        horizontal_vps: (0..3).filter(|&a| a != va).map(|a| to_px(vp_of(&cols[a], fs_sc))).collect(),
        focal_px: Some(f),
        focal_from_frame: own,
        distortion: if distorted { rf.k } else { 0.0 },
        up_in_camera: Some(up),
        axis_segments,
        rms_px: rf.rms,
        focal_rel_sigma: rf.sigma_log_f,
        up_ambiguity_rad: up_ambiguity,
        focal_ambiguity,
        alternatives,
    })
}

/// The camera that undistorts segments for focal `f` and distortion `k` (`None`: pinhole, no
/// distortion, or parameters the model refuses).
fn cam_for_undistort(model: FieldModel, f: f64, k: f64, pp: [f64; 2]) -> Option<Camera> {
    if model == FieldModel::Pinhole || k == 0.0 { None } else { camera_of(model, f, k, pp).ok() }
}

/// Cells per side of the grid that groups the vertical segments for [`vertical_jackknife`].
const JACKKNIFE_GRID: usize = 4;

/// Delete-one-region jackknife σ of the vertical direction, radians: the vertical segments are
/// grouped by the cell of a [`JACKKNIFE_GRID`]² grid their midpoint falls in, and the vertical
/// vanishing point is refitted without each group. Verticals from several structures that
/// agree give about the fit's own σ; a family that mixes two slightly different directions (a
/// door's edges and a poster's slanted stripes within the inlier angle) moves with the group
/// left out, which the per-segment fit, taking its residuals as independent, cannot show
/// (rendered corridor: 2.4° off with a reported 0.5°). 0 with fewer than two groups.
fn vertical_jackknife(
    vert: &[&Segment],
    cam: Option<&Camera>,
    c: &Vector2<f64>,
    scale: f64,
    f: f64,
    img: &GrayImage,
) -> f64 {
    let cell_of = |s: &Segment| {
        let m = (s.p0 + s.p1) / 2.0;
        let gx = ((m.x / img.width as f64) * JACKKNIFE_GRID as f64).clamp(0.0, JACKKNIFE_GRID as f64 - 1.0) as usize;
        let gy = ((m.y / img.height as f64) * JACKKNIFE_GRID as f64).clamp(0.0, JACKKNIFE_GRID as f64 - 1.0) as usize;
        gy * JACKKNIFE_GRID + gx
    };
    let lines: Vec<(usize, Vector3<f64>, f64)> = vert
        .iter()
        .filter_map(|s| {
            let u = Segment { p0: undistort(cam, &s.p0, c, f)?, p1: undistort(cam, &s.p1, c, f)? };
            Some((cell_of(s), line_of(&u, c, scale), u.length()))
        })
        .collect();
    let mut cells: Vec<usize> = lines.iter().map(|l| l.0).collect();
    cells.sort_unstable();
    cells.dedup();
    if cells.len() < 2 {
        return 0.0;
    }
    let fs = f / scale;
    let dir = |skip: Option<usize>| {
        let l: Vec<(Vector3<f64>, f64)> = lines.iter().filter(|x| Some(x.0) != skip).map(|x| (x.1, x.2)).collect();
        dir_of(&refine_vp(&l), fs)
    };
    let all = dir(None);
    let g = cells.len() as f64;
    let ss: f64 = cells.iter().map(|&cell| dir(Some(cell)).dot(&all).abs().clamp(-1.0, 1.0).acos().powi(2)).sum();
    ((g - 1.0) / g * ss).sqrt()
}

/// The vertical axis of a Manhattan frame: the axis closest to the IMU gravity, else to image
/// up (−y), signed to point up. Returns its column and the up direction.
fn vertical_axis(r: &Matrix3<f64>, hint: &ExtractionHint) -> (usize, Vector3<f64>) {
    let (va, _) = (0..3)
        .map(|a| {
            let d = r.column(a);
            (a, hint.gravity_in_camera.map_or(d.y.abs(), |g| d.dot(&g.normalize()).abs()))
        })
        .max_by(|x, y| x.1.total_cmp(&y.1))
        .unwrap_or((0, 0.0));
    let up = r.column(va).into_owned();
    let flip = match hint.gravity_in_camera {
        Some(g) => up.dot(&g) > 0.0,
        None => up.y > 0.0,
    };
    (va, if flip { -up } else { up })
}

/// Another reading of the frame's lines: a Manhattan hypothesis other than the one used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alternative {
    /// Its support relative to the chosen hypothesis, counting only the vanishing points the
    /// two do not share (segment length; <= 1).
    pub support_ratio: f64,
    /// Angle between its up direction and the chosen one, radians.
    pub up_angle_rad: f64,
    /// Its focal length when its own vanishing points give one, pixels.
    pub focal_px: Option<f64>,
    /// Whether it competes for the vertical and was refined on all segments (then its support
    /// compares the two verticals on the segments they do not share); only these count in
    /// [`ClassicalFields::up_ambiguity_rad`].
    pub refined: bool,
}

/// The hypotheses after the first (the chosen one) whose vertical axis the extractor would
/// accept, compared with the chosen up direction `up` and focal length `f`.
fn alternatives(
    hyps: &[Hypothesis],
    segs: &[Segment],
    chosen: &Refined,
    up: &Vector3<f64>,
    hint: &ExtractionHint,
    cfg: &ClassicalConfig,
    refine: impl Fn(&Hypothesis) -> Refined,
) -> Vec<Alternative> {
    let Some(best) = hyps.first() else { return Vec::new() };
    let (va, _) = vertical_axis(&chosen.frame.r, hint);
    let mut out: Vec<Alternative> = Vec::new();
    for h in hyps.iter().skip(1) {
        let (_, u) = vertical_axis(&h.frame.r, hint);
        if hint.gravity_in_camera.is_none() && (-u.y).clamp(-1.0, 1.0).acos() > cfg.max_tilt_rad {
            continue;
        }
        let angle = u.dot(up).clamp(-1.0, 1.0).acos();
        if !(SAME_VERTICAL_RAD..COMPETING_VERTICAL_RAD).contains(&angle) {
            // Compared on what they do not share: two readings that pair the same strong
            // family (the floor lines) with different partners differ only in those partners.
            let (theirs, ours) = (h.support_beyond(best), best.support_beyond(h));
            out.push(Alternative {
                support_ratio: if ours > 0.0 { (theirs / ours).min(1.0) } else { 1.0 },
                up_angle_rad: angle,
                focal_px: h.own.then_some(h.frame.f),
                refined: false,
            });
            continue;
        }
        // A competitor for the vertical, refined on all segments like the chosen reading: a
        // family split by uncorrected distortion (the columns of a chessboard seen through a
        // barrel lens) refines onto the chosen frame, a distinct structure stays apart.
        let r = refine(h);
        let (vb, u) = vertical_axis(&r.frame.r, hint);
        let angle = u.dot(up).clamp(-1.0, 1.0).acos();
        if out.iter().any(|a| a.refined && (a.up_angle_rad - angle).abs() < 0.2f64.to_radians()) {
            continue; // the same local optimum again
        }
        // Support of the two verticals on the segments they do not share.
        let (mut theirs, mut ours) = (0.0, 0.0);
        for ((sg, a), b) in segs.iter().zip(&chosen.assign).zip(&r.assign) {
            match (*a == Some(va), *b == Some(vb)) {
                (true, false) => ours += sg.length(),
                (false, true) => theirs += sg.length(),
                _ => {}
            }
        }
        out.push(Alternative {
            support_ratio: if ours > 0.0 { (theirs / ours).min(1.0) } else { 1.0 },
            up_angle_rad: angle,
            focal_px: (h.own && r.sigma_log_f.is_finite()).then_some(r.frame.f),
            refined: true,
        });
    }
    out
}

/// Alternatives whose vertical lies within this angle of the chosen one compete with it: two
/// near-vertical line families (a door's edges and the slightly slanted stripes of a poster
/// beside it) that the image-up prior cannot tell apart. A reading farther off puts another
/// scene axis up; the image-up prior (roll and pitch rarely beyond 45°) settles those, and the
/// rendered corridor study finds the chosen reading right whenever the competitors are that far.
const COMPETING_VERTICAL_RAD: f64 = 15.0 * std::f64::consts::PI / 180.0;

/// Alternatives whose vertical lies within this angle of the chosen one share its vertical
/// line family and differ in a horizontal one (paired with another horizontal vanishing point,
/// the orthonormalised vertical moves a little). They do not compete for the vertical, and
/// their support is mostly the shared family's: a poorer horizontal pairing (a poster's stripes
/// against the floor lines) scores nearly as high and would call every such frame ambiguous
/// (the corridor study: 24 of 147 frames with the focal length right to 0.3 % lost it).
const SAME_VERTICAL_RAD: f64 = std::f64::consts::PI / 180.0;

/// How far the frame's competing readings spread its up direction and focal length (the
/// chosen reading stays; its covariance widens to cover them): the
/// standard deviations (radians; of log f) of the mixture of the chosen hypothesis and its
/// competitors for the vertical (between [`SAME_VERTICAL_RAD`] and [`COMPETING_VERTICAL_RAD`]
/// from it), each weighted by its support.
/// Zero when nothing competes. In the rendered corridor study two of the three single views
/// that were confidently wrong had such a competitor, a striped poster's family against the
/// true verticals (5.6° off the gravity with a reported 0.34°, and f +58 % at a reported 0.4 %;
/// 5.5° at 0.66°); the third mixed both in one family ([`vertical_jackknife`]).
fn ambiguity(alts: &[Alternative], f: f64) -> (f64, f64) {
    let near: Vec<&Alternative> = alts
        .iter()
        .filter(|a| a.refined && (SAME_VERTICAL_RAD..COMPETING_VERTICAL_RAD).contains(&a.up_angle_rad))
        .collect();
    let total = 1.0 + near.iter().map(|a| a.support_ratio).sum::<f64>();
    let var_up = near.iter().map(|a| a.support_ratio * a.up_angle_rad.powi(2)).sum::<f64>() / total;
    let var_f =
        near.iter().filter_map(|a| a.focal_px.map(|fa| a.support_ratio * (fa / f).ln().powi(2))).sum::<f64>() / total;
    (var_up.sqrt(), var_f.sqrt())
}

/// Barrel-distortion starts of the alternation per model (normalised units; about 6 % and
/// 12 % radial shrink at the corner of a 60° vfov 4:3 image for the division model).
fn barrel_guesses(model: FieldModel) -> &'static [f64] {
    match model {
        FieldModel::Pinhole => &[],
        FieldModel::Division => &[-0.15, -0.3],
        FieldModel::SimpleRadial => &[-0.1, -0.2],
        FieldModel::Ucm => &[0.3, 0.6],
    }
}

/// Result of [`alternate`]: the refined frame (and whether its focal is the frame's own) and
/// the last vanishing points.
type Alternation = (Option<(Refined, bool, Vec<Hypothesis>)>, Vec<Vp>);

/// Rounds of "undistort with the current estimate, detect vanishing points, refine the
/// Manhattan frame" from distortion `k` and focal `f_cur` (spec §6.2 a).
#[allow(clippy::too_many_arguments)]
fn alternate<R: Rng + ?Sized>(
    segs: &[Segment],
    c: &Vector2<f64>,
    scale: f64,
    pp: [f64; 2],
    cfg: &ClassicalConfig,
    hint: &ExtractionHint,
    f_range: (f64, f64),
    k_prior: (f64, f64),
    free_k: bool,
    k: f64,
    f_cur: Option<f64>,
    rng: &mut R,
) -> Result<Alternation, Error> {
    let distorted = cfg.model != FieldModel::Pinhole;
    let (mut k, mut f_cur) = (k, f_cur);
    let rounds = if free_k { cfg.alternations.max(1) } else { 1 };
    let mut found: Option<(Refined, bool, Vec<Hypothesis>)> = None;
    let mut last_vps: Vec<Vp> = Vec::new();
    for _ in 0..rounds {
        // Undistort the segments with the current estimate (identity for k = 0).
        let cam = match (distorted && k != 0.0, f_cur) {
            (true, Some(f)) => Some(camera_of(cfg.model, f, k, pp)?),
            _ => None,
        };
        let fu = f_cur.unwrap_or(1.0);
        // Distortion the segments of this round were undistorted with (0: none).
        let k_used = if cam.is_some() { k } else { 0.0 };
        let useg: Vec<Segment> = segs
            .iter()
            .map(|s| match (undistort(cam.as_ref(), &s.p0, c, fu), undistort(cam.as_ref(), &s.p1, c, fu)) {
                (Some(p0), Some(p1)) => Segment { p0, p1 },
                _ => Segment { p0: s.p0, p1: s.p0 + Vector2::new(1e-9, 0.0) },
            })
            .collect();
        let vps = detect_vps(&useg, c, scale, cfg, rng);
        let hyps = manhattan_hypotheses(&vps, &useg, c, scale, cfg, f_range, hint.focal_px);
        let Some(&Hypothesis { frame: fr, own, .. }) = hyps.first() else {
            last_vps = vps;
            break;
        };
        let rf = refine_frame(segs, fr, k, k_prior, cfg.model, own, free_k && own, c, scale, cfg);
        let ok = rf.frame.f.is_finite() && rf.frame.f >= f_range.0 * 0.9 && rf.frame.f <= f_range.1 * 1.1;
        if !ok {
            break;
        }
        let settled = (rf.k - k_used).abs() < cfg.alternation_tolerance;
        k = rf.k;
        f_cur = Some(rf.frame.f);
        last_vps = vps;
        found = Some((rf, own, hyps));
        if settled {
            // Undistorting with this k again would find the same vanishing points.
            break;
        }
    }
    Ok((found, last_vps))
}

/// Up field only (no focal length): from the vanishing point whose segments are closest to
/// image-vertical, the non-parametric field of §6.1.7 with the sign from image up.
fn up_only(
    img: &GrayImage,
    cfg: &ClassicalConfig,
    segs: &[Segment],
    vps: &[Vp],
    c: &Vector2<f64>,
    scale: f64,
    hint: &ExtractionHint,
) -> Result<ClassicalFields, Error> {
    let verticality = |vp: &Vp| {
        let mut a: Vec<f64> = vp
            .inliers
            .iter()
            .map(|&i| {
                let d = segs[i].p1 - segs[i].p0;
                d.x.abs().atan2(d.y.abs())
            })
            .collect();
        a.sort_by(f64::total_cmp);
        a.get(a.len() / 2).copied().unwrap_or(f64::INFINITY)
    };
    let total: f64 = segs.iter().map(Segment::length).sum();
    let best =
        vps.iter().filter(|vp| !is_texture(segs, vp, scale)).min_by(|a, b| verticality(a).total_cmp(&verticality(b)));
    let frac = best.map_or(0.0, |b| b.length / total.max(1e-300));
    let Some(vp) = best.filter(|b| verticality(b) < 30f64.to_radians()) else {
        return Err(Error::NoVerticalVanishingPoint {
            inlier_fraction: frac,
            min_fraction: cfg.min_inlier_fraction,
            candidates: segs.len(),
        });
    };
    let s = cfg.field_scale.max(1);
    let (fw, fh) = (img.width / s, img.height / s);
    let n = fw * fh;
    let sf = s as f64;
    let sigma = cfg.kernel_fraction * scale / sf;
    let vert: Vec<&Segment> = vp.inliers.iter().map(|&i| &segs[i]).collect();
    let ang = |s: &Segment| {
        let d = s.p1 - s.p0;
        2.0 * d.y.atan2(d.x)
    };
    let dens = blur(&rasterise(&vert, sf, fw, fh, |_| 1.0), fw, fh, sigma);
    let tx = blur(&rasterise(&vert, sf, fw, fh, |s| ang(s).cos()), fw, fh, sigma);
    let ty = blur(&rasterise(&vert, sf, fw, fh, |s| ang(s).sin()), fw, fh, sigma);
    let w0 = vert.iter().map(|s| s.length()).sum::<f64>() / (sf * vert.len().max(1) as f64);
    let v = vp.v;
    // Sign reference: towards / away from the VP with the image-up prior at the centre.
    let sgn = if v.y.abs() > 1e-12 { -v.y.signum() } else { 1.0 };
    let mut up = vec![[0.0f32, -1.0]; n];
    let mut up_c = vec![0.0f32; n];
    for row in 0..fh {
        for col in 0..fw {
            let i = row * fw + col;
            if dens[i] <= 1e-12 {
                continue;
            }
            let p = Vector2::new(sf * col as f64 + (sf - 1.0) / 2.0, sf * row as f64 + (sf - 1.0) / 2.0);
            let m = (p - c) / scale;
            let reference = Vector2::new(v.x - m.x * v.z, v.y - m.y * v.z) * sgn;
            let a = 0.5 * ty[i].atan2(tx[i]);
            let mut dir = Vector2::new(a.cos(), a.sin());
            if dir.dot(&reference) < 0.0 {
                dir = -dir;
            }
            let kappa = (tx[i].hypot(ty[i]) / dens[i]).min(1.0);
            up[i] = [dir.x as f32, dir.y as f32];
            up_c[i] = (kappa.powi(4) * (1.0 - (-dens[i] / w0.max(1e-9)).exp())) as f32;
        }
    }
    let up_in_camera = hint.focal_px.map(|f| {
        let u = dir_of(&v, f / scale);
        if u.y > 0.0 { -u } else { u }
    });
    Ok(ClassicalFields {
        observation: FieldObservation::new(
            img.width as u32,
            img.height as u32,
            PerspectiveFields {
                width: fw,
                height: fh,
                up,
                latitude: vec![0.0; n],
                up_confidence: up_c,
                latitude_confidence: vec![0.0; n],
            },
        )
        .with_effective_samples(vert.len().max(1) as f64),
        segments: segs.to_vec(),
        vertical_vp: Vector3::new(v.x * scale + c.x * v.z, v.y * scale + c.y * v.z, v.z),
        horizontal_vps: Vec::new(),
        focal_px: hint.focal_px,
        focal_from_frame: false,
        distortion: 0.0,
        up_in_camera,
        axis_segments: [vert.len(), 0, 0],
        rms_px: f64::NAN,
        focal_rel_sigma: f64::INFINITY,
        up_ambiguity_rad: 0.0,
        focal_ambiguity: 0.0,
        alternatives: Vec::new(),
    })
}
