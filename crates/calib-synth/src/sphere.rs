//! Sphere-target scenes for the LiDAR-camera calibrator (spec sphere.md A.8): a ray-cast camera
//! image of one or more balls (Lambertian shading, textured background, supersampling, blur,
//! noise, damage / occlusion, distortion through any [`CameraModel`]) and LiDAR sweeps from
//! beam models (spinning multi-beam, solid-state grid, rosette) with switchable realistic
//! error terms (per-beam range and elevation bias, limb mixed pixels, grazing dropouts,
//! outliers). Ground truth is returned alongside.
//!
//! Frames: camera optical frame (x right, y down, z forward); LiDAR frame REP-103 (x forward,
//! z up). `camera_from_lidar` maps LiDAR points into the camera frame. Units: m, rad, px.
use calib_core::camera::CameraModel;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, StandardNormal};

/// The ground-truth extrinsic of spec A.8: `Rot(2, -1.5, 3 deg about x, y, z) * R0` with
/// `R0` the LiDAR (x fwd, z up) to camera (z fwd, y down) axis permutation, t = (5, -12, 8) cm.
pub fn default_camera_from_lidar() -> Isometry3<f64> {
    let r0 = Rotation3::from_matrix_unchecked(Matrix3::new(0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0));
    let d = Rotation3::from_euler_angles(2f64.to_radians(), -1.5f64.to_radians(), 3f64.to_radians());
    Isometry3::from_parts(Translation3::new(0.05, -0.12, 0.08), UnitQuaternion::from_rotation_matrix(&(d * r0)))
}

/// Ball centres in the camera frame for `n` scenes: depth uniform in `depth_m`, off-axis angle
/// up to `max_off_axis_deg`, azimuth cycling through the four image quadrants; the vertical
/// component is scaled by `vertical_scale` (e.g. 0.6 for a 16:9 image).
pub fn scene_centres<R: Rng + ?Sized>(
    n: usize,
    depth_m: (f64, f64),
    max_off_axis_deg: f64,
    vertical_scale: f64,
    rng: &mut R,
) -> Vec<Vector3<f64>> {
    (0..n)
        .map(|i| {
            let d = rng.random_range(depth_m.0..depth_m.1);
            let th = rng.random_range(0.3..1.0f64).sqrt() * max_off_axis_deg.to_radians();
            let q = (i % 4) as f64;
            let ph = (q + rng.random_range(0.1..0.9)) * std::f64::consts::FRAC_PI_2;
            let dir = Vector3::new(th.sin() * ph.cos(), th.sin() * ph.sin() * vertical_scale, th.cos());
            dir.normalize() * d
        })
        .collect()
}

/// One ball in the camera image.
#[derive(Clone, Debug, PartialEq)]
pub struct Ball {
    /// Centre, camera frame, m.
    pub center_cam: Vector3<f64>,
    /// Radius, m.
    pub radius_m: f64,
    /// Albedo colour, RGB.
    pub rgb: [u8; 3],
}

/// Damage of the first ball (applied in the image around its projected centre).
#[derive(Clone, Debug, PartialEq)]
pub enum Damage {
    /// A chord cut: the part of the disc beyond a line, covering `removed_fraction` of the
    /// radius from the far edge, is painted with the background (a missing chunk).
    Chord {
        /// Direction of the cut side from the centre, rad (image angle).
        direction_rad: f64,
        /// Depth of the cut as a fraction of the apparent radius (0..2).
        depth_fraction: f64,
    },
    /// A dark dirt patch inside the disc (does not touch the contour when small).
    Patch {
        /// Patch centre offset from the ball centre, fraction of the apparent radius.
        offset: Vector2<f64>,
        /// Patch radius, fraction of the apparent radius.
        radius_fraction: f64,
    },
}

/// A vertical pole in front of everything.
#[derive(Clone, Debug, PartialEq)]
pub struct Pole {
    /// Column of the pole axis, px.
    pub u_px: f64,
    /// Half width, px.
    pub half_width_px: f64,
    /// Colour, RGB.
    pub rgb: [u8; 3],
}

/// Camera rendering settings.
#[derive(Clone, Debug, PartialEq)]
pub struct ImageRenderConfig {
    /// Width, px.
    pub width: usize,
    /// Height, px.
    pub height: usize,
    /// Sub-samples per axis near ball contours.
    pub supersample: usize,
    /// Gaussian blur emulating optics, px.
    pub blur_sigma_px: f64,
    /// Additive Gaussian noise, grey levels.
    pub noise_sigma: f64,
    /// Ambient fraction of the shading (0..1).
    pub ambient: f64,
    /// Direction from the surface to the light, camera frame.
    pub light_dir_cam: Vector3<f64>,
    /// Damage of the first ball.
    pub damage: Option<Damage>,
    /// Occluding pole.
    pub pole: Option<Pole>,
}

impl Default for ImageRenderConfig {
    fn default() -> Self {
        Self {
            width: 1280,
            height: 720,
            supersample: 4,
            blur_sigma_px: 0.8,
            noise_sigma: 3.0,
            ambient: 0.35,
            light_dir_cam: Vector3::new(-0.3, -0.5, -0.8),
            damage: None,
            pole: None,
        }
    }
}

/// A rendered image with its ground truth.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderedImage {
    /// Width, px.
    pub width: usize,
    /// Height, px.
    pub height: usize,
    /// RGB8, row-major.
    pub rgb: Vec<u8>,
    /// Exact image of each ball centre (through the camera model), px.
    pub centers_px: Vec<Option<Vector2<f64>>>,
}

fn background(u: f64, v: f64) -> [f64; 3] {
    let g = 90.0 + 30.0 * (u / 37.0).sin() * (v / 23.0).cos() + 10.0 * ((u + 2.0 * v) / 11.0).sin();
    [g, g * 0.97, g * 1.03]
}

fn ray_sphere(d: &Vector3<f64>, c: &Vector3<f64>, r: f64) -> Option<f64> {
    let b = d.dot(c);
    let disc = b * b - (c.norm_squared() - r * r);
    if disc < 0.0 {
        return None;
    }
    let t = b - disc.sqrt();
    (t > 0.0).then_some(t)
}

/// Renders balls seen by `camera` (sRGB-free linear 8-bit).
pub fn render_balls<R: Rng + ?Sized>(
    camera: &dyn CameraModel,
    balls: &[Ball],
    cfg: &ImageRenderConfig,
    rng: &mut R,
) -> RenderedImage {
    let (w, h) = (cfg.width, cfg.height);
    let light = cfg.light_dir_cam.normalize();
    let centers_px: Vec<Option<Vector2<f64>>> = balls.iter().map(|b| camera.project(&b.center_cam)).collect();
    let pin = camera.pinhole();
    let f = 0.5 * (pin.fx + pin.fy);
    // Apparent radius of the first ball for the damage geometry.
    let rho0 = balls.first().map(|b| f * (b.radius_m / b.center_cam.norm()).asin().tan()).unwrap_or(0.0);
    let shade = |u: f64, v: f64| -> [f64; 3] {
        let bg = background(u, v);
        if let Some(p) = &cfg.pole
            && (u - p.u_px).abs() <= p.half_width_px
        {
            return p.rgb.map(|c| c as f64);
        }
        let Some(d) = camera.lift(&Vector2::new(u, v)) else {
            return bg;
        };
        let mut best: Option<(f64, usize)> = None;
        for (i, b) in balls.iter().enumerate() {
            if let Some(t) = ray_sphere(&d, &b.center_cam, b.radius_m)
                && best.is_none_or(|(bt, _)| t < bt)
            {
                best = Some((t, i));
            }
        }
        let Some((t, i)) = best else {
            return bg;
        };
        if i == 0
            && let (Some(dmg), Some(c)) = (&cfg.damage, centers_px[0])
        {
            let off = Vector2::new(u, v) - c;
            match dmg {
                Damage::Chord { direction_rad, depth_fraction } => {
                    let n = Vector2::new(direction_rad.cos(), direction_rad.sin());
                    if off.dot(&n) > rho0 * (1.0 - depth_fraction) {
                        return bg;
                    }
                }
                Damage::Patch { offset, radius_fraction } => {
                    if (off / rho0 - offset).norm() < *radius_fraction {
                        return [20.0, 20.0, 20.0];
                    }
                }
            }
        }
        let b = &balls[i];
        let n = (d * t - b.center_cam) / b.radius_m;
        let s = n.dot(&light).clamp(0.0, 1.0) * (1.0 - cfg.ambient) + cfg.ambient;
        b.rgb.map(|c| c as f64 * s)
    };
    // Pixels whose bearing is within a margin of a contour are supersampled.
    let near_contour = |u: f64, v: f64| -> bool {
        if let Some(p) = &cfg.pole
            && ((u - p.u_px).abs() - p.half_width_px).abs() < 1.5
        {
            return true;
        }
        let Some(d) = camera.lift(&Vector2::new(u, v)) else {
            return false;
        };
        balls.iter().any(|b| {
            let dist = b.center_cam.norm();
            let alpha = (b.radius_m / dist).asin();
            let ang = (d.dot(&b.center_cam) / dist).clamp(-1.0, 1.0).acos();
            (ang - alpha).abs() * f < 2.0 || (cfg.damage.is_some() && ang < alpha)
        })
    };
    let ss = cfg.supersample.max(1);
    let mut img = vec![[0f64; 3]; w * h];
    for y in 0..h {
        for x in 0..w {
            let (u, v) = (x as f64, y as f64);
            img[y * w + x] = if ss > 1 && near_contour(u, v) {
                let mut acc = [0f64; 3];
                for sy in 0..ss {
                    for sx in 0..ss {
                        let du = (sx as f64 + 0.5) / ss as f64 - 0.5;
                        let dv = (sy as f64 + 0.5) / ss as f64 - 0.5;
                        let c = shade(u + du, v + dv);
                        for k in 0..3 {
                            acc[k] += c[k];
                        }
                    }
                }
                acc.map(|a| a / (ss * ss) as f64)
            } else {
                shade(u, v)
            };
        }
    }
    let img = blur_rgb(&img, w, h, cfg.blur_sigma_px);
    let noise = Normal::new(0.0, cfg.noise_sigma.max(1e-12)).ok();
    let mut rgb = Vec::with_capacity(w * h * 3);
    for p in &img {
        for c in p {
            let n = match (&noise, cfg.noise_sigma > 0.0) {
                (Some(nd), true) => nd.sample(rng),
                _ => 0.0,
            };
            rgb.push((c + n).round().clamp(0.0, 255.0) as u8);
        }
    }
    RenderedImage { width: w, height: h, rgb, centers_px }
}

fn blur_rgb(img: &[[f64; 3]], w: usize, h: usize, sigma: f64) -> Vec<[f64; 3]> {
    if sigma <= 0.0 {
        return img.to_vec();
    }
    let rad = (3.0 * sigma).ceil() as isize;
    let mut k: Vec<f64> = (-rad..=rad).map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp()).collect();
    let s: f64 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    let clampi = |v: isize, n: usize| v.clamp(0, n as isize - 1) as usize;
    let mut tmp = vec![[0f64; 3]; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut a = [0f64; 3];
            for (j, kv) in k.iter().enumerate() {
                let xx = clampi(x as isize + j as isize - rad, w);
                for c in 0..3 {
                    a[c] += kv * img[y * w + xx][c];
                }
            }
            tmp[y * w + x] = a;
        }
    }
    let mut out = vec![[0f64; 3]; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut a = [0f64; 3];
            for (j, kv) in k.iter().enumerate() {
                let yy = clampi(y as isize + j as isize - rad, h);
                for c in 0..3 {
                    a[c] += kv * tmp[yy * w + x][c];
                }
            }
            out[y * w + x] = a;
        }
    }
    out
}

/// Ray pattern of a LiDAR.
#[derive(Clone, Debug, PartialEq)]
pub enum BeamModel {
    /// Spinning multi-beam (OS1-32/64/128-like): beams uniform over `v_fov_deg`, `columns`
    /// azimuths over 360 degrees, the same rays every sweep.
    Spinning {
        /// Beams.
        beams: usize,
        /// Elevation range (low, high), degrees.
        v_fov_deg: (f64, f64),
        /// Azimuth columns per revolution.
        columns: usize,
    },
    /// Solid-state forward grid (MLX-120-like), the same rays every sweep.
    SolidState {
        /// Horizontal field of view, degrees (centred on x).
        h_fov_deg: f64,
        /// Vertical field of view, degrees (centred on the horizon).
        v_fov_deg: f64,
        /// Grid step, degrees.
        step_deg: f64,
    },
    /// Non-repetitive rosette (Mid-360-like): `az = w1 t`, `el = offset + A sin(w2 t)`,
    /// coverage densifies over time; rays never repeat.
    Rosette {
        /// Points per sweep.
        points_per_sweep: usize,
        /// Elevation range (low, high), degrees.
        v_fov_deg: (f64, f64),
        /// Laser channels (each with its own bias).
        channels: usize,
    },
}

impl BeamModel {
    /// OS1-like spinning LiDAR with `beams` beams over +-22.5 degrees, 1024 columns.
    pub fn spinning(beams: usize) -> Self {
        BeamModel::Spinning { beams, v_fov_deg: (-22.5, 22.5), columns: 1024 }
    }

    fn channels(&self) -> usize {
        match self {
            BeamModel::Spinning { beams, .. } => *beams,
            BeamModel::SolidState { v_fov_deg, step_deg, .. } => (v_fov_deg / step_deg).floor() as usize + 1,
            BeamModel::Rosette { channels, .. } => (*channels).max(1),
        }
    }
}

/// Error terms of the simulated LiDAR.
#[derive(Clone, Debug, PartialEq)]
pub struct LidarErrorModel {
    /// Zero-mean range noise per return, m.
    pub range_sigma_m: f64,
    /// Per-beam constant range bias, std, m.
    pub beam_range_bias_sigma_m: f64,
    /// Per-beam constant elevation error, std, rad.
    pub beam_elevation_sigma_rad: f64,
    /// Drop returns with incidence above this, degrees.
    pub dropout_incidence_deg: Option<f64>,
    /// Fraction of returns replaced by random near ranges.
    pub outlier_fraction: f64,
    /// Beam divergence (full angle) for limb mixed pixels, rad; 0 disables them.
    pub mixed_pixel_divergence_rad: f64,
}

impl LidarErrorModel {
    /// Zero-mean range noise only.
    pub fn zero_mean(range_sigma_m: f64) -> Self {
        Self {
            range_sigma_m,
            beam_range_bias_sigma_m: 0.0,
            beam_elevation_sigma_rad: 0.0,
            dropout_incidence_deg: None,
            outlier_fraction: 0.0,
            mixed_pixel_divergence_rad: 0.0,
        }
    }

    /// The "realistic" model of spec A.8: per-beam range bias N(0, 1 cm), elevation error
    /// N(0, 0.05 deg), dropout above 75 degrees incidence, 1 % outliers, limb mixed pixels
    /// with 3 mrad divergence.
    pub fn realistic(range_sigma_m: f64) -> Self {
        Self {
            range_sigma_m,
            beam_range_bias_sigma_m: 0.01,
            beam_elevation_sigma_rad: 0.05f64.to_radians(),
            dropout_incidence_deg: Some(75.0),
            outlier_fraction: 0.01,
            mixed_pixel_divergence_rad: 3e-3,
        }
    }
}

/// The LiDAR world: balls and planes (ground, walls), all in the LiDAR frame.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct LidarWorld {
    /// Balls: centre (m), radius (m).
    pub balls: Vec<(Vector3<f64>, f64)>,
    /// Planes `n . p = d` (unit n).
    pub planes: Vec<(Vector3<f64>, f64)>,
    /// Returns beyond this range are lost, m.
    pub max_range_m: f64,
}

impl LidarWorld {
    /// One ball over a ground plane `z = -ground_depth_m`; `ground_depth_m = None` for no
    /// ground.
    pub fn ball(center: Vector3<f64>, radius_m: f64, ground_depth_m: Option<f64>) -> Self {
        let mut planes = Vec::new();
        if let Some(g) = ground_depth_m {
            planes.push((Vector3::new(0.0, 0.0, 1.0), -g));
        }
        Self { balls: vec![(center, radius_m)], planes, max_range_m: 30.0 }
    }

    /// Nearest hit along unit direction `d`: range and, for a ball hit, its index.
    fn cast(&self, d: &Vector3<f64>) -> Option<(f64, Option<usize>)> {
        let mut best: Option<(f64, Option<usize>)> = None;
        for (i, (c, r)) in self.balls.iter().enumerate() {
            if let Some(t) = ray_sphere(d, c, *r)
                && best.is_none_or(|(bt, _)| t < bt)
            {
                best = Some((t, Some(i)));
            }
        }
        for (n, off) in &self.planes {
            let den = n.dot(d);
            if den.abs() > 1e-9 {
                let t = off / den;
                if t > 0.0 && best.is_none_or(|(bt, _)| t < bt) {
                    best = Some((t, None));
                }
            }
        }
        best.filter(|(t, _)| *t <= self.max_range_m)
    }

    fn cast_background(&self, d: &Vector3<f64>) -> Option<f64> {
        let mut best: Option<f64> = None;
        for (n, off) in &self.planes {
            let den = n.dot(d);
            if den.abs() > 1e-9 {
                let t = off / den;
                if t > 0.0 && best.is_none_or(|b| t < b) {
                    best = Some(t);
                }
            }
        }
        best.filter(|t| *t <= self.max_range_m)
    }
}

/// One sweep.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct LidarSweep {
    /// Points, LiDAR frame, m.
    pub points: Vec<Vector3<f64>>,
    /// Ray id of each point (repeats across sweeps for repetitive patterns).
    pub ray_ids: Vec<u32>,
}

/// A simulated LiDAR with its per-beam errors drawn once.
#[derive(Clone, Debug, PartialEq)]
pub struct LidarSensor {
    /// Ray pattern.
    pub model: BeamModel,
    /// Error terms.
    pub errors: LidarErrorModel,
    /// Per-beam elevation error, rad.
    pub beam_elevation_err: Vec<f64>,
    /// Per-beam range bias, m.
    pub beam_range_bias: Vec<f64>,
}

impl LidarSensor {
    /// Draws the per-beam errors from `seed`.
    pub fn new(model: BeamModel, errors: LidarErrorModel, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = model.channels();
        let mut g = |s: f64| -> Vec<f64> {
            (0..n)
                .map(|_| {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    z * s
                })
                .collect()
        };
        let beam_elevation_err = g(errors.beam_elevation_sigma_rad);
        let beam_range_bias = g(errors.beam_range_bias_sigma_m);
        Self { model, errors, beam_elevation_err, beam_range_bias }
    }

    /// Rays of sweep `sweep_index`: (nominal direction, beam, ray id), restricted to
    /// azimuths within `az_window` = (centre, half width) rad when given.
    fn rays(&self, sweep_index: usize, az_window: Option<(f64, f64)>) -> Vec<(f64, f64, usize, u32)> {
        let in_win = |az: f64| {
            az_window.is_none_or(|(c, hw)| {
                ((az - c + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI).abs() <= hw
            })
        };
        let mut out = Vec::new();
        match &self.model {
            BeamModel::Spinning { beams, v_fov_deg, columns } => {
                for b in 0..*beams {
                    let el = if *beams > 1 {
                        v_fov_deg.0 + (v_fov_deg.1 - v_fov_deg.0) * b as f64 / (*beams - 1) as f64
                    } else {
                        0.5 * (v_fov_deg.0 + v_fov_deg.1)
                    }
                    .to_radians();
                    for c in 0..*columns {
                        let az = (c as f64 * 360.0 / *columns as f64 - 180.0).to_radians();
                        if in_win(az) {
                            out.push((az, el, b, (b * columns + c) as u32));
                        }
                    }
                }
            }
            BeamModel::SolidState { h_fov_deg, v_fov_deg, step_deg } => {
                let nh = (h_fov_deg / step_deg).floor() as usize + 1;
                let nv = (v_fov_deg / step_deg).floor() as usize + 1;
                for row in 0..nv {
                    let el = (-0.5 * v_fov_deg + row as f64 * step_deg).to_radians();
                    for col in 0..nh {
                        let az = (-0.5 * h_fov_deg + col as f64 * step_deg).to_radians();
                        if in_win(az) {
                            out.push((az, el, row, (row * nh + col) as u32));
                        }
                    }
                }
            }
            BeamModel::Rosette { points_per_sweep, v_fov_deg, channels } => {
                let (w1, w2) = (2.0 * std::f64::consts::PI * 10.0, 2.0 * std::f64::consts::PI * 1371.7);
                let mid = 0.5 * (v_fov_deg.0 + v_fov_deg.1);
                let amp = 0.5 * (v_fov_deg.1 - v_fov_deg.0);
                let dt = 0.1 / *points_per_sweep as f64;
                for i in 0..*points_per_sweep {
                    let k = sweep_index * points_per_sweep + i;
                    let t = k as f64 * dt;
                    let az =
                        ((w1 * t + 0.37 * (t * 3.1).sin()).rem_euclid(std::f64::consts::TAU)) - std::f64::consts::PI;
                    let el = (mid + amp * (w2 * t).sin()).to_radians();
                    if in_win(az) {
                        out.push((az, el, k % channels.max(&1), k as u32));
                    }
                }
            }
        }
        out
    }

    /// One sweep of `world`, azimuths restricted to `az_window` (centre, half width, rad).
    pub fn sweep<R: Rng + ?Sized>(
        &self,
        world: &LidarWorld,
        sweep_index: usize,
        az_window: Option<(f64, f64)>,
        rng: &mut R,
    ) -> LidarSweep {
        let e = &self.errors;
        let dir = |az: f64, el: f64| Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
        let mut out = LidarSweep::default();
        for (az, el, beam, id) in self.rays(sweep_index, az_window) {
            let nominal = dir(az, el);
            let truedir = dir(az, el + self.beam_elevation_err[beam]);
            let Some((t, ball)) = world.cast(&truedir) else {
                continue;
            };
            let mut range = t;
            if let Some(bi) = ball {
                let (c, r) = world.balls[bi];
                let n = (truedir * t - c) / r;
                let cos_inc = -n.dot(&truedir);
                if let Some(max) = e.dropout_incidence_deg
                    && cos_inc < max.to_radians().cos()
                {
                    continue;
                }
            }
            // Limb mixed pixels: the footprint straddles the ball's silhouette.
            if e.mixed_pixel_divergence_rad > 0.0 {
                for (c, r) in &world.balls {
                    let along = truedir.dot(c);
                    if along <= 0.0 {
                        continue;
                    }
                    let hd = (c - truedir * along).norm();
                    let wfp = 0.5 * e.mixed_pixel_divergence_rad * along;
                    if (hd - r).abs() < wfp {
                        let frac_on = ((r - hd + wfp) / (2.0 * wfp)).clamp(0.0, 1.0);
                        let sphere_r = along - (r * r - hd.min(*r).powi(2)).max(0.0).sqrt();
                        let bg = world.cast_background(&truedir).unwrap_or(world.max_range_m);
                        if rng.random::<f64>() < 0.5 {
                            range = frac_on * sphere_r + (1.0 - frac_on) * bg;
                        }
                    }
                }
            }
            range += self.beam_range_bias[beam];
            let z: f64 = StandardNormal.sample(rng);
            range += z * e.range_sigma_m;
            if e.outlier_fraction > 0.0 && rng.random::<f64>() < e.outlier_fraction {
                range = rng.random_range(0.3..range.max(0.31));
            }
            out.points.push(nominal * range);
            out.ray_ids.push(id);
        }
        out
    }
}

/// Azimuth window (centre, half width) around a LiDAR-frame point with a margin, rad.
pub fn window_around(center_lidar: &Vector3<f64>, radius_m: f64, margin_rad: f64) -> (f64, f64) {
    let az = center_lidar.y.atan2(center_lidar.x);
    let d = center_lidar.norm();
    let el = (center_lidar.z / d).asin();
    let half = (radius_m / d).asin() / el.cos().max(0.1) + margin_rad;
    (az, half)
}

/// Ball centre in the LiDAR frame from its camera-frame centre.
pub fn to_lidar(camera_from_lidar: &Isometry3<f64>, center_cam: &Vector3<f64>) -> Vector3<f64> {
    (camera_from_lidar.inverse() * Point3::from(*center_cam)).coords
}

#[cfg(test)]
mod tests {
    use super::*;
    use calib_core::camera::Pinhole;

    #[test]
    fn render_centre_pixel_is_ball_colour() {
        let cam = Pinhole::new(900.0, 900.0, 64.0, 48.0).unwrap();
        let cfg = ImageRenderConfig {
            width: 128,
            height: 96,
            noise_sigma: 0.0,
            ambient: 1.0,
            ..ImageRenderConfig::default()
        };
        let ball = Ball { center_cam: Vector3::new(0.0, 0.0, 3.0), radius_m: 0.1, rgb: [230, 120, 30] };
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let im = render_balls(&cam, &[ball], &cfg, &mut rng);
        let i = (48 * 128 + 64) * 3;
        // Ambient 1 => flat albedo; blur of a 30 px disc keeps the centre exact.
        assert_eq!(&im.rgb[i..i + 3], &[230, 120, 30]);
        assert!((im.centers_px[0].unwrap() - Vector2::new(64.0, 48.0)).norm() < 1e-9);
    }

    #[test]
    fn spinning_scan_hits_ball_at_its_range() {
        let s = LidarSensor::new(BeamModel::spinning(32), LidarErrorModel::zero_mean(0.0), 1);
        let c = Vector3::new(2.0, 0.1, 0.0);
        let world = LidarWorld::ball(c, 0.1, Some(1.5));
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let sw = s.sweep(&world, 0, Some(window_around(&c, 0.1, 0.05)), &mut rng);
        let on: Vec<_> = sw.points.iter().filter(|p| ((*p - c).norm() - 0.1).abs() < 1e-9).collect();
        assert!(on.len() > 10, "{}", on.len());
    }
}
