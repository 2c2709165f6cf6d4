//! Ground-truth perspective fields (up vector and latitude, spec perspective.md §6.4) with
//! noise and outliers, for the perspective-field calibrator.
//!
//! Fields are evaluated exactly through the calib-core camera model at the full-resolution
//! centres of the field pixels: field pixel (row i, col j) of a `w x h` field over a `W x H`
//! image with `s = W/w` sits at `(s·j + (s−1)/2, s·i + (s−1)/2)`.
pub use calib_core::camera::PerspectiveFields;
use calib_core::camera::{Camera, CameraModel, Division, Pinhole, SimpleRadial, Ucm, field_at, up_from_roll_pitch};
use nalgebra::{Vector2, Vector3};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// Noise model of synthetic fields.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldNoise {
    /// σ of the rotation applied to each up vector, radians.
    pub up_sigma_rad: f64,
    /// σ of the noise added to each latitude, radians.
    pub latitude_sigma_rad: f64,
    /// Fraction of pixels whose up vector is replaced by a uniform random direction (and,
    /// drawn independently, whose latitude is replaced by a uniform value in ±90°).
    pub outlier_fraction: f64,
}

impl FieldNoise {
    /// No noise.
    pub fn none() -> Self {
        Self { up_sigma_rad: 0.0, latitude_sigma_rad: 0.0, outlier_fraction: 0.0 }
    }
}

/// Image size and field resolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FieldGrid {
    /// Image width, pixels.
    pub image_width: u32,
    /// Image height, pixels.
    pub image_height: u32,
    /// Field width (the image scaled by `image_width / field_width`).
    pub field_width: usize,
    /// Field height.
    pub field_height: usize,
}

/// Fields of `camera` for the unit up direction `up_in_camera` (optical frame; gravity is
/// its negative), with noise.
pub fn perspective_fields<R: Rng + ?Sized>(
    camera: &Camera,
    up_in_camera: &Vector3<f64>,
    grid: &FieldGrid,
    noise: &FieldNoise,
    rng: &mut R,
) -> PerspectiveFields {
    let (field_width, field_height) = (grid.field_width, grid.field_height);
    let n = field_width * field_height;
    let s = grid.image_width as f64 / field_width.max(1) as f64;
    let mut out = PerspectiveFields {
        width: field_width,
        height: field_height,
        up: vec![[0.0, -1.0]; n],
        latitude: vec![0.0; n],
        up_confidence: vec![0.0; n],
        latitude_confidence: vec![0.0; n],
    };
    let u = up_in_camera.normalize();
    for row in 0..field_height {
        for col in 0..field_width {
            let px = Vector2::new(s * col as f64 + (s - 1.0) / 2.0, s * row as f64 + (s - 1.0) / 2.0);
            let Some(f) = field_at(camera, &px, &u) else { continue };
            let i = row * field_width + col;
            let a: f64 = if rng.random::<f64>() < noise.outlier_fraction {
                f.up.y.atan2(f.up.x) + rng.random_range(-std::f64::consts::PI..std::f64::consts::PI)
            } else {
                let e: f64 = StandardNormal.sample(rng);
                f.up.y.atan2(f.up.x) + e * noise.up_sigma_rad
            };
            let lat = if rng.random::<f64>() < noise.outlier_fraction {
                rng.random_range(-std::f64::consts::FRAC_PI_2..std::f64::consts::FRAC_PI_2)
            } else {
                let e: f64 = StandardNormal.sample(rng);
                (f.latitude + e * noise.latitude_sigma_rad)
                    .clamp(-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2)
            };
            out.up[i] = [a.cos() as f32, a.sin() as f32];
            out.latitude[i] = lat as f32;
            out.up_confidence[i] = 1.0;
            out.latitude_confidence[i] = 1.0;
        }
    }
    out
}

/// Camera families of the perspective-field solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldCameraKind {
    /// Pinhole.
    Pinhole,
    /// One-parameter Brown radial.
    SimpleRadial,
    /// One-parameter division.
    Division,
    /// Unified camera model.
    Ucm,
}

/// A random scene: one camera (square pixels, centred principal point) and per-view up
/// directions.
#[derive(Debug, Clone, PartialEq)]
pub struct PerspectiveScene {
    /// The camera.
    pub camera: Camera,
    /// Image width.
    pub image_width: u32,
    /// Image height.
    pub image_height: u32,
    /// Per view unit up direction in the camera frame.
    pub ups: Vec<Vector3<f64>>,
    /// Per view (roll, pitch), radians.
    pub roll_pitch: Vec<(f64, f64)>,
}

/// Sampling of GeoCalib's OpenPano set: vfov ~ U[20°, 105°], roll, pitch ~ U[−45°, 45°];
/// distortion Brown k ~ U[−0.15, 0.15] (limited so the image corner stays inside the
/// monotone radius), division λ ~ U[−0.5, 0.1], UCM ξ ~ U[0, 0.9].
pub fn random_scene<R: Rng + ?Sized>(
    kind: FieldCameraKind,
    views: usize,
    image_width: u32,
    image_height: u32,
    rng: &mut R,
) -> PerspectiveScene {
    let (w, h) = (image_width as f64, image_height as f64);
    let vfov = rng.random_range(20f64..105.0).to_radians();
    let f = h / 2.0 / (vfov / 2.0).tan();
    let c = ((w - 1.0) / 2.0, (h - 1.0) / 2.0);
    // Square pixels and finite f: Pinhole::new cannot fail here.
    let pin = Pinhole { fx: f, fy: f, cx: c.0, cy: c.1 };
    let camera: Camera = match kind {
        FieldCameraKind::Pinhole => pin.into(),
        FieldCameraKind::SimpleRadial => {
            let mut k = rng.random_range(-0.15..0.15);
            if k < 0.0 {
                let rmax = (w / 2.0).hypot(h / 2.0) / f * 1.05;
                k = f64::max(k, -(2.0f64 / 3.0).powi(2) / (3.0 * rmax * rmax));
            }
            SimpleRadial { k_matrix: pin, k }.into()
        }
        FieldCameraKind::Division => Division { k_matrix: pin, lambda: rng.random_range(-0.5..0.1) }.into(),
        FieldCameraKind::Ucm => Ucm { k_matrix: pin, xi: rng.random_range(0.0..0.9) }.into(),
    };
    let q = std::f64::consts::FRAC_PI_4;
    let roll_pitch: Vec<(f64, f64)> = (0..views).map(|_| (rng.random_range(-q..q), rng.random_range(-q..q))).collect();
    PerspectiveScene {
        camera,
        image_width,
        image_height,
        ups: roll_pitch.iter().map(|&(r, p)| up_from_roll_pitch(r, p)).collect(),
        roll_pitch,
    }
}

impl PerspectiveScene {
    /// Focal length (fy) of the scene's camera, pixels.
    pub fn focal_px(&self) -> f64 {
        self.camera.pinhole().fy
    }

    /// Vertical field of view of the scene's camera, radians.
    pub fn vfov_rad(&self) -> f64 {
        2.0 * (self.image_height as f64 / (2.0 * self.focal_px())).atan()
    }

    /// Edge-to-edge vertical field of view: the angle between the rays of the top and
    /// bottom image edges on the vertical through the principal point, radians (the
    /// angle the image spans; equal to [`Self::vfov_rad`] for the pinhole).
    pub fn edge_vfov_rad(&self) -> f64 {
        let c = self.camera.pinhole();
        let h = self.image_height as f64;
        match (
            self.camera.lift(&Vector2::new(c.cx, c.cy - h / 2.0)),
            self.camera.lift(&Vector2::new(c.cx, c.cy + h / 2.0)),
        ) {
            (Some(a), Some(b)) => a.normalize().dot(&b.normalize()).clamp(-1.0, 1.0).acos(),
            _ => f64::NAN,
        }
    }

    /// The distortion parameter (0 for the pinhole).
    pub fn distortion(&self) -> f64 {
        match &self.camera {
            Camera::SimpleRadial(m) => m.k,
            Camera::Division(m) => m.lambda,
            Camera::Ucm(m) => m.xi,
            _ => 0.0,
        }
    }

    /// Noisy fields of every view.
    pub fn fields<R: Rng + ?Sized>(
        &self,
        field_width: usize,
        field_height: usize,
        noise: &FieldNoise,
        rng: &mut R,
    ) -> Vec<PerspectiveFields> {
        self.ups
            .iter()
            .map(|u| {
                perspective_fields(
                    &self.camera,
                    u,
                    &FieldGrid {
                        image_width: self.image_width,
                        image_height: self.image_height,
                        field_width,
                        field_height,
                    },
                    noise,
                    rng,
                )
            })
            .collect()
    }
}

/// World-to-camera rotation of (roll, pitch, yaw): `R = R_z(r)·R_x(p)·R_y(y)` with the world
/// y axis pointing down (spec §1), so `R·(0, −1, 0) = up_from_roll_pitch(r, p)`.
pub fn camera_from_world(roll: f64, pitch: f64, yaw: f64) -> nalgebra::Matrix3<f64> {
    let (cr, sr) = (roll.cos(), roll.sin());
    let (cp, sp) = (pitch.cos(), pitch.sin());
    let (cy, sy) = (yaw.cos(), yaw.sin());
    let rz = nalgebra::Matrix3::new(cr, sr, 0.0, -sr, cr, 0.0, 0.0, 0.0, 1.0);
    let rx = nalgebra::Matrix3::new(1.0, 0.0, 0.0, 0.0, cp, sp, 0.0, -sp, cp);
    let ry = nalgebra::Matrix3::new(cy, 0.0, -sy, 0.0, 1.0, 0.0, sy, 0.0, cy);
    rz * rx * ry
}

/// 8-bit grey image of a Manhattan scene: `lines` random 3D segments along the three world
/// axes (2–4 m long, centres in a 10 x 6 x 10 m box around the camera), rendered through
/// the exact projection (so distorted models give curved lines) as dark 2-px strokes on a
/// light background.
pub fn render_manhattan<R: Rng + ?Sized>(
    camera: &Camera,
    camera_from_world: &nalgebra::Matrix3<f64>,
    width: usize,
    height: usize,
    lines: usize,
    rng: &mut R,
) -> Vec<u8> {
    const BACKGROUND: u8 = 200;
    const INK: u8 = 40;
    const NEAR_M: f64 = 0.3;
    let mut img = vec![BACKGROUND; width * height];
    let mut drawn = 0;
    let mut tries = 0;
    while drawn < lines && tries < lines * 50 {
        tries += 1;
        let axis = rng.random_range(0..3usize);
        let centre =
            Vector3::new(rng.random_range(-5.0..5.0), rng.random_range(-3.0..3.0), rng.random_range(-5.0..5.0));
        let mut dir = Vector3::zeros();
        dir[axis] = 1.0;
        let half = rng.random_range(1.0..2.0);
        let (a, b) = (camera_from_world * (centre - dir * half), camera_from_world * (centre + dir * half));
        if a.z < NEAR_M && b.z < NEAR_M {
            continue;
        }
        let (Some(pa), Some(pb)) = (camera.project(&a.map(|v| v)), camera.project(&b)) else {
            // Clip to the near plane by sampling; skip lines with an end point not imaged.
            continue;
        };
        let samples = ((pb - pa).norm() * 2.0).clamp(2.0, 20_000.0) as usize;
        let mut any = false;
        for s in 0..=samples {
            let t = s as f64 / samples as f64;
            let Some(px) = camera.project(&(a + (b - a) * t)) else { continue };
            let (x, y) = (px.x.round() as i64, px.y.round() as i64);
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let (xx, yy) = (x + dx, y + dy);
                if xx >= 0 && yy >= 0 && (xx as usize) < width && (yy as usize) < height {
                    img[yy as usize * width + xx as usize] = INK;
                    any = true;
                }
            }
        }
        drawn += usize::from(any);
    }
    img
}

// ---------------------------------------------------------------------------------------------
// Rendered man-made scenes (street of buildings, corridor, room with boxes).
// ---------------------------------------------------------------------------------------------

/// Kinds of man-made scene [`build_scene`] makes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SceneKind {
    /// A street: two rows of building facades (windows, floor bands, doors, shop fronts) on a
    /// ground plane with sidewalks and lane markings, a few kiosks at random yaw, leaning
    /// boards and graffiti stripes at random angles.
    Street,
    /// A corridor: tiled floor, walls with doors, baseboards and posters, a ceiling with light
    /// panels and tiles; a few boxes and a leaning board at random angles.
    Corridor,
    /// A room with boxes: plank floor, walls with shelves and posters, a dozen printed boxes
    /// (half aligned with the room, half at random yaw, some stacked) and an oblique board.
    Boxes,
}

/// One texture layer: a periodic grid of rectangles (period `pu x pv`, rectangle
/// `[ou, ou + w) x [ov, ov + h)` within each cell; a period of 0 means one rectangle) painted
/// with `fill` (plus a per-cell uniform jitter of ±`jitter`/2) inside the bounds, in the
/// layer's coordinates rotated by `angle` from the surface's (u, v).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Layer {
    pu: f64,
    pv: f64,
    ou: f64,
    ov: f64,
    w: f64,
    h: f64,
    fill: f64,
    jitter: f64,
    angle: f64,
    bounds: [f64; 4],
    seed: u64,
}

impl Layer {
    fn grid(pu: f64, pv: f64, ou: f64, ov: f64, w: f64, h: f64, fill: f64) -> Self {
        Self { pu, pv, ou, ov, w, h, fill, jitter: 0.0, angle: 0.0, bounds: UNBOUNDED, seed: 0 }
    }
    fn jitter(mut self, j: f64, seed: u64) -> Self {
        self.jitter = j;
        self.seed = seed;
        self
    }
    fn within(mut self, u0: f64, u1: f64, v0: f64, v1: f64) -> Self {
        self.bounds = [u0, u1, v0, v1];
        self
    }
    fn rotated(mut self, angle: f64) -> Self {
        self.angle = angle;
        self
    }
}

const UNBOUNDED: [f64; 4] = [-1e9, 1e9, -1e9, 1e9];

/// Surface texture: base albedo (0..1) and layers painted in order.
#[derive(Debug, Clone, PartialEq)]
struct Material {
    base: f64,
    layers: Vec<Layer>,
}

/// A textured planar rectangle: points `o + u·e1 + v·e2`, `u ∈ [u0, u1]`, `v ∈ [v0, v1]`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Quad {
    o: Vector3<f64>,
    e1: Vector3<f64>,
    e2: Vector3<f64>,
    n: Vector3<f64>,
    range: [f64; 4],
    material: usize,
}

/// A group of quads with a bounding sphere (radius infinite: always tested).
#[derive(Debug, Clone, PartialEq)]
struct Object {
    centre: Vector3<f64>,
    radius: f64,
    quads: Vec<Quad>,
}

/// A gravity-aligned scene of textured planar surfaces (world frame of spec §1: y down,
/// ground at `y = ground_y`), built by [`build_scene`], rendered by [`render_scene`].
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// What it is.
    pub kind: SceneKind,
    /// Height of the ground / floor plane (world y, metres; the eye of a standing camera is
    /// at y = 0).
    pub ground_y: f64,
    objects: Vec<Object>,
    materials: Vec<Material>,
    /// Allowed camera positions: x range, z range (metres, at y = 0).
    viewpoints: [f64; 4],
    /// Camera yaw range, radians.
    yaw_range: (f64, f64),
    /// Surfaces whose direction is not one of the three world axes (clutter).
    pub oblique_surfaces: usize,
    sun: Vector3<f64>,
    ambient: f64,
    sky: bool,
}

/// Settings of [`render_scene`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderSettings {
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Samples per pixel along each axis (2: 2x2 box-filtered supersampling).
    pub supersampling: usize,
    /// σ of the additive Gaussian sensor noise, grey levels.
    pub noise_sigma: f64,
}

impl Default for RenderSettings {
    fn default() -> Self {
        Self { width: 640, height: 480, supersampling: 2, noise_sigma: 2.0 }
    }
}

fn hash01(seed: u64, i: i64, j: i64) -> f64 {
    let mut z = seed
        .wrapping_add((i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
        .wrapping_add((j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

/// ∫_{−∞}^{t} of the periodic indicator of `[o, o + w)` (period `p`, or one pulse if `p <= 0`).
fn pulse_integral(t: f64, p: f64, o: f64, w: f64) -> f64 {
    if p <= 0.0 || w >= p {
        if p > 0.0 {
            return t;
        }
        return (t - o).clamp(0.0, w);
    }
    let x = t - o;
    let k = (x / p).floor();
    k * w + (x - k * p).clamp(0.0, w)
}

/// Fraction of `[x − r, x + r]` inside the pulses (box filter of the sample footprint); a
/// pulse width of 1e8 or more covers everything.
fn coverage(x: f64, r: f64, p: f64, o: f64, w: f64) -> f64 {
    if w >= 1e8 {
        return 1.0;
    }
    ((pulse_integral(x + r, p, o, w) - pulse_integral(x - r, p, o, w)) / (2.0 * r)).clamp(0.0, 1.0)
}

/// Fraction of `[x − r, x + r]` inside `[lo, hi]`.
fn interval_coverage(x: f64, r: f64, lo: f64, hi: f64) -> f64 {
    ((x + r).min(hi) - (x - r).max(lo)).max(0.0) / (2.0 * r)
}

impl Material {
    fn albedo(&self, u: f64, v: f64, r: f64) -> f64 {
        let mut a = self.base;
        for l in &self.layers {
            let b = l.bounds;
            let inb = interval_coverage(u, r, b[0], b[1]) * interval_coverage(v, r, b[2], b[3]);
            if inb <= 0.0 {
                continue;
            }
            let (lu, lv) = if l.angle == 0.0 {
                (u, v)
            } else {
                let (s, c) = l.angle.sin_cos();
                (c * u + s * v, -s * u + c * v)
            };
            let cov = coverage(lu, r, l.pu, l.ou, l.w) * coverage(lv, r, l.pv, l.ov, l.h) * inb;
            if cov <= 0.0 {
                continue;
            }
            let mut fill = l.fill;
            if l.jitter > 0.0 {
                let cu = if l.pu > 0.0 { ((lu - l.ou) / l.pu).floor() as i64 } else { 0 };
                let cv = if l.pv > 0.0 { ((lv - l.ov) / l.pv).floor() as i64 } else { 0 };
                fill += l.jitter * (hash01(l.seed, cu, cv) - 0.5);
            }
            a += (fill - a) * cov;
        }
        a.clamp(0.0, 1.0)
    }
}

/// Builder of a scene's surfaces.
struct SceneBuilder {
    objects: Vec<Object>,
    materials: Vec<Material>,
    oblique: usize,
}

impl SceneBuilder {
    fn material(&mut self, base: f64, layers: Vec<Layer>) -> usize {
        self.materials.push(Material { base, layers });
        self.materials.len() - 1
    }

    fn quad(o: Vector3<f64>, e1: Vector3<f64>, e2: Vector3<f64>, range: [f64; 4], material: usize) -> Quad {
        Quad { o, e1, e2, n: e1.cross(&e2), range, material }
    }

    fn object(&mut self, quads: Vec<Quad>, unbounded: bool) {
        let mut pts = Vec::new();
        for q in &quads {
            for (u, v) in [(0, 2), (0, 3), (1, 2), (1, 3)] {
                pts.push(q.o + q.e1 * q.range[u] + q.e2 * q.range[v]);
            }
        }
        let centre = pts.iter().fold(Vector3::zeros(), |a, p| a + p) / pts.len().max(1) as f64;
        let radius = if unbounded {
            f64::INFINITY
        } else {
            pts.iter().map(|p| (p - centre).norm()).fold(0.0, f64::max) * 1.0001 + 1e-9
        };
        self.objects.push(Object { centre, radius, quads });
    }

    /// A box `[x0, x1] x [ground − height, ground] x [z0, z1]` in a frame rotated by `yaw`
    /// about the vertical through `(cx, cz)`; `mats` for the faces (+x, −x, +z, −z, top).
    /// Texture coordinates: u along the face horizontally, v up from the box bottom.
    #[allow(clippy::too_many_arguments)]
    fn add_box(&mut self, cx: f64, cz: f64, sx: f64, sz: f64, bottom_y: f64, height: f64, yaw: f64, mats: [usize; 5]) {
        let (s, c) = yaw.sin_cos();
        let ax = Vector3::new(c, 0.0, s);
        let az = Vector3::new(-s, 0.0, c);
        let up = Vector3::new(0.0, -1.0, 0.0);
        let ctr = Vector3::new(cx, bottom_y, cz);
        let (hx, hz) = (sx / 2.0, sz / 2.0);
        let q = vec![
            // +x face: u along +z, v up.
            Self::quad(ctr + ax * hx, az, up, [-hz, hz, 0.0, height], mats[0]),
            Self::quad(ctr - ax * hx, -az, up, [-hz, hz, 0.0, height], mats[1]),
            Self::quad(ctr + az * hz, -ax, up, [-hx, hx, 0.0, height], mats[2]),
            Self::quad(ctr - az * hz, ax, up, [-hx, hx, 0.0, height], mats[3]),
            Self::quad(ctr + up * height, ax, az, [-hx, hx, -hz, hz], mats[4]),
        ];
        if (yaw / std::f64::consts::FRAC_PI_2).fract().abs() > 1e-9 {
            self.oblique += 4;
        }
        self.object(q, false);
    }

    /// A flat board of size `a x b` at `centre`, with random orientation (oblique clutter).
    fn add_board<R: Rng + ?Sized>(&mut self, centre: Vector3<f64>, a: f64, b: f64, mat: usize, rng: &mut R) {
        let axis = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let rot = nalgebra::Rotation3::from_scaled_axis(axis.normalize() * rng.random_range(0.4..1.2));
        let e1 = rot * Vector3::x();
        let e2 = rot * Vector3::y();
        self.object(vec![Self::quad(centre, e1, e2, [-a / 2.0, a / 2.0, -b / 2.0, b / 2.0], mat)], false);
        self.oblique += 1;
    }

    /// A printed box material: cardboard with tape, a label with "text" lines, maybe stripes.
    fn box_material<R: Rng + ?Sized>(&mut self, size: f64, rng: &mut R) -> usize {
        let base = rng.random_range(0.45..0.75);
        let mut layers = vec![];
        // Tape band around the middle.
        let tape = rng.random_range(0.04..0.07);
        layers.push(Layer::grid(0.0, 0.0, -1e9, size * 0.5 - tape / 2.0, 2e9, tape, base * 0.7));
        // A label with text lines.
        let (lw, lh) = (size * rng.random_range(0.3..0.5), size * rng.random_range(0.15..0.3));
        let (lu, lv) = (rng.random_range(-size * 0.4..0.0), size * rng.random_range(0.55..0.75));
        layers.push(Layer::grid(0.0, 0.0, lu, lv, lw, lh, 0.92));
        let line = lh / 5.0;
        layers.push(Layer::grid(0.0, line * 1.6, lu + lw * 0.1, lv + line * 0.5, lw * 0.7, line * 0.6, 0.15).within(
            lu,
            lu + lw,
            lv + line * 0.3,
            lv + lh - line * 0.3,
        ));
        if rng.random::<f64>() < 0.4 {
            // Printed diagonal stripes (non-Manhattan edges on a Manhattan surface).
            let p = rng.random_range(0.05..0.12);
            layers.push(
                Layer::grid(p, 0.0, 0.0, 0.0, p / 2.0, 0.0, base * 0.45).rotated(rng.random_range(0.3..1.2)).within(
                    -1e9,
                    1e9,
                    size * 0.05,
                    size * 0.4,
                ),
            );
        }
        let seed = rng.random::<u64>();
        let _ = seed;
        self.material(base, layers)
    }

    fn finish(
        self,
        kind: SceneKind,
        ground_y: f64,
        viewpoints: [f64; 4],
        yaw_range: (f64, f64),
        indoor: bool,
    ) -> Scene {
        Scene {
            kind,
            ground_y,
            objects: self.objects,
            materials: self.materials,
            viewpoints,
            yaw_range,
            oblique_surfaces: self.oblique,
            sun: Vector3::new(0.45, -0.75, 0.35).normalize(),
            ambient: if indoor { 0.55 } else { 0.4 },
            sky: !indoor,
        }
    }
}

fn street<R: Rng + ?Sized>(rng: &mut R) -> Scene {
    let g = 1.6;
    let mut b = SceneBuilder { objects: Vec::new(), materials: Vec::new(), oblique: 0 };
    let up = Vector3::new(0.0, -1.0, 0.0);
    // Ground: asphalt, sidewalks with paving joints, dashed centre line, kerbs.
    let half = 6.0;
    let all = (-1e9, 2e9);
    let ground = b.material(
        0.22,
        vec![
            // Sidewalks (lighter), their paving joints, kerbs, dashed centre line.
            Layer::grid(0.0, 0.0, all.0, all.0, all.1, all.1, 0.5).within(half - 2.5, 1e9, -1e9, 1e9),
            Layer::grid(0.0, 0.0, all.0, all.0, all.1, all.1, 0.5).within(-1e9, -half + 2.5, -1e9, 1e9),
            Layer::grid(0.6, 0.0, 0.0, all.0, 0.04, all.1, 0.32).within(half - 2.4, 1e9, -1e9, 1e9),
            Layer::grid(0.0, 0.6, all.0, 0.0, all.1, 0.04, 0.32).within(half - 2.4, 1e9, -1e9, 1e9),
            Layer::grid(0.6, 0.0, 0.0, all.0, 0.04, all.1, 0.32).within(-1e9, -half + 2.4, -1e9, 1e9),
            Layer::grid(0.0, 0.6, all.0, 0.0, all.1, 0.04, 0.32).within(-1e9, -half + 2.4, -1e9, 1e9),
            Layer::grid(0.0, 0.0, half - 2.6, all.0, 0.12, all.1, 0.7),
            Layer::grid(0.0, 0.0, -half + 2.48, all.0, 0.12, all.1, 0.7),
            Layer::grid(0.0, 6.0, -0.07, 0.0, 0.14, 3.0, 0.85),
        ],
    );
    b.object(
        vec![SceneBuilder::quad(
            Vector3::new(0.0, g, 0.0),
            Vector3::x(),
            Vector3::z(),
            [-200.0, 200.0, -200.0, 200.0],
            ground,
        )],
        true,
    );
    // Building rows; side = −1: left (facade faces +x), +1: right (faces −x).
    for side in [-1.0f64, 1.0] {
        let mut z = -40.0;
        while z < 90.0 {
            let len = rng.random_range(6.0..16.0);
            let height = rng.random_range(7.0..24.0);
            let setback = rng.random_range(0.0..2.0);
            let xf = side * (half + setback);
            let floor_h = rng.random_range(2.8..3.5);
            let bay = rng.random_range(1.8..3.0);
            let (ww, wh) = (bay * rng.random_range(0.4..0.6), floor_h * rng.random_range(0.4..0.55));
            let wall = rng.random_range(0.35..0.8);
            let glass = rng.random_range(0.08..0.3);
            let seed = rng.random::<u64>();
            let frame = 0.07;
            let mut layers =
                vec![
                    // Floor bands (slabs) from the second floor up.
                    Layer::grid(0.0, floor_h, -1e9, floor_h - 0.12, 2e9, 0.25, wall * 0.75)
                        .within(-1e9, 1e9, floor_h, 1e9),
                    // Window frames then glass.
                    Layer::grid(
                        bay,
                        floor_h,
                        (bay - ww) / 2.0 - frame,
                        floor_h * 0.3 - frame,
                        ww + 2.0 * frame,
                        wh + 2.0 * frame,
                        0.9,
                    )
                    .within(0.3, len - 0.3, floor_h, height - 0.5),
                    Layer::grid(bay, floor_h, (bay - ww) / 2.0, floor_h * 0.3, ww, wh, glass)
                        .jitter(0.15, seed)
                        .within(0.3, len - 0.3, floor_h, height - 0.5),
                    // Window crossbars.
                    Layer::grid(bay, floor_h, bay / 2.0 - 0.03, floor_h * 0.3, 0.06, wh, 0.85).within(
                        0.3,
                        len - 0.3,
                        floor_h,
                        height - 0.5,
                    ),
                    // Cornice at the top.
                    Layer::grid(0.0, 0.0, -1e9, height - 0.4, 2e9, 0.4, wall * 0.6),
                ];
            // Ground floor: a shop window or doors.
            if rng.random::<f64>() < 0.5 {
                layers.push(Layer::grid(0.0, 0.0, 0.8, 0.4, len - 1.6, 2.2, 0.15).jitter(0.1, seed ^ 1));
                layers.push(Layer::grid(1.5, 0.0, 0.8, 0.4, 0.08, 2.2, 0.8).within(0.8, len - 0.8, -1e9, 1e9));
                layers.push(Layer::grid(0.0, 0.0, 0.5, 2.8, len - 1.0, 0.35, rng.random_range(0.6..0.95)));
            } else {
                let dw = 1.1;
                layers.push(Layer::grid(0.0, 0.0, len / 2.0 - dw / 2.0 - 0.1, 0.0, dw + 0.2, 2.4, 0.85));
                layers.push(Layer::grid(0.0, 0.0, len / 2.0 - dw / 2.0, 0.0, dw, 2.3, rng.random_range(0.1..0.35)));
                layers.push(
                    Layer::grid(bay, 0.0, (bay - ww) / 2.0, 0.9, ww, 1.2, glass)
                        .within(0.3, len / 2.0 - dw, -1e9, 1e9)
                        .jitter(0.1, seed ^ 2),
                );
            }
            if rng.random::<f64>() < 0.25 {
                // Graffiti stripes at a random angle on the ground floor.
                let p = rng.random_range(0.15..0.4);
                let u0 = rng.random_range(0.0..len * 0.5);
                layers.push(
                    Layer::grid(p, 0.0, 0.0, 0.0, p * 0.4, 1e9, rng.random_range(0.1..0.9))
                        .rotated(rng.random_range(-1.2..1.2))
                        .within(u0, u0 + rng.random_range(1.0..3.0), 0.2, rng.random_range(1.0..2.0)),
                );
            }
            let front = b.material(wall, layers);
            let side_mat = b.material(
                wall * 0.9,
                vec![
                    Layer::grid(0.0, floor_h, -1e9, floor_h - 0.12, 2e9, 0.25, wall * 0.7)
                        .within(-1e9, 1e9, floor_h, 1e9),
                ],
            );
            let depth = 12.0;
            // Facade: u along +z (left) or −z (right) so that u grows along the facade.
            let (e1, o) = if side < 0.0 {
                (Vector3::z(), Vector3::new(xf, g, z))
            } else {
                (-Vector3::z(), Vector3::new(xf, g, z + len))
            };
            let mut quads = vec![SceneBuilder::quad(o, e1, up, [0.0, len, 0.0, height], front)];
            // Side walls (visible where neighbours are set back).
            let dx = Vector3::new(side, 0.0, 0.0);
            quads.push(SceneBuilder::quad(Vector3::new(xf, g, z), dx, up, [0.0, depth, 0.0, height], side_mat));
            quads.push(SceneBuilder::quad(Vector3::new(xf, g, z + len), dx, up, [0.0, depth, 0.0, height], side_mat));
            b.object(quads, false);
            z += len;
        }
    }
    // Street ends.
    for (zz, dir) in [(90.0, -1.0), (-40.0, 1.0)] {
        let m = b.material(
            0.55,
            vec![
                Layer::grid(2.5, 3.2, 0.7, 1.0, 1.1, 1.4, 0.2).jitter(0.15, 7).within(-half, half, 3.0, 30.0),
                Layer::grid(0.0, 3.2, 0.0, 3.0, 1e9, 0.2, 0.4),
            ],
        );
        b.object(
            vec![SceneBuilder::quad(
                Vector3::new(0.0, g, zz),
                Vector3::new(dir, 0.0, 0.0),
                up,
                [-half - 3.0, half + 3.0, 0.0, 30.0],
                m,
            )],
            false,
        );
    }
    // Kiosks / bins at random yaw on the sidewalks, leaning boards.
    for _ in 0..rng.random_range(2..5) {
        let x = (half - 1.2) * if rng.random::<bool>() { 1.0 } else { -1.0 };
        let zc = rng.random_range(-10.0..50.0);
        let s = rng.random_range(0.8..1.6);
        let m = b.box_material(s, rng);
        let m2 = b.box_material(s, rng);
        b.add_box(x, zc, s, s * 0.8, g, s * 1.4, rng.random_range(0.2..1.3), [m, m2, m, m2, m]);
    }
    for _ in 0..3 {
        let m =
            b.material(0.7, vec![Layer::grid(0.3, 0.0, 0.0, 0.0, 0.1, 1e9, 0.25).rotated(rng.random_range(0.0..3.0))]);
        let x = (half - 1.0) * if rng.random::<bool>() { 1.0 } else { -1.0 };
        let c = Vector3::new(x, g - 1.0, rng.random_range(0.0..40.0));
        b.add_board(c, rng.random_range(1.0..2.0), rng.random_range(0.6..1.5), m, rng);
    }
    b.finish(SceneKind::Street, g, [-2.5, 2.5, 0.0, 20.0], (-std::f64::consts::PI, std::f64::consts::PI), false)
}

fn corridor<R: Rng + ?Sized>(rng: &mut R) -> Scene {
    let (g, ceil, hw, z0, z1) = (1.5, -1.2, 1.5, -8.0, 45.0);
    let height = g - ceil;
    let up = Vector3::new(0.0, -1.0, 0.0);
    let mut b = SceneBuilder { objects: Vec::new(), materials: Vec::new(), oblique: 0 };
    let tile = rng.random_range(0.45..0.7);
    let seed = rng.random::<u64>();
    let floor = b.material(
        0.3,
        vec![
            Layer::grid(tile, tile, 0.0, 0.0, tile - 0.02, tile - 0.02, 0.6).jitter(0.12, seed),
            Layer::grid(tile * 2.0, tile * 2.0, 0.0, 0.0, tile, tile, 0.5).jitter(0.1, seed ^ 9),
        ],
    );
    b.object(
        vec![SceneBuilder::quad(Vector3::new(0.0, g, 0.0), Vector3::x(), Vector3::z(), [-hw, hw, z0, z1], floor)],
        false,
    );
    let ceiling = b.material(
        0.75,
        vec![
            Layer::grid(0.6, 0.6, 0.0, 0.0, 0.58, 0.58, 0.8),
            Layer::grid(0.0, 3.0, -0.3, 0.6, 0.6, 1.2, 0.98).jitter(0.02, seed ^ 3),
        ],
    );
    b.object(
        vec![SceneBuilder::quad(Vector3::new(0.0, ceil, 0.0), Vector3::x(), Vector3::z(), [-hw, hw, z0, z1], ceiling)],
        false,
    );
    for side in [-1.0f64, 1.0] {
        let wall = rng.random_range(0.55..0.85);
        let spacing = rng.random_range(3.5..6.0);
        let off = rng.random_range(0.0..spacing);
        let door = rng.random_range(0.15..0.45);
        let mut layers = vec![
            Layer::grid(0.0, 0.0, 0.0, 0.0, 1e9, 0.12, wall * 0.45),
            Layer::grid(spacing, 0.0, off - 0.08, 0.0, 1.06, 2.18, 0.92),
            Layer::grid(spacing, 0.0, off, 0.0, 0.9, 2.1, door).jitter(0.1, seed ^ 5),
            Layer::grid(spacing, 0.0, off + 0.75, 1.0, 0.08, 0.05, 0.9),
            Layer::grid(0.0, 0.0, 0.0, 2.3, 1e9, 0.05, wall * 0.8),
        ];
        // Posters between the doors (some with stripes at random angles).
        for k in 0..6 {
            let u = off + spacing * (k as f64 + 0.5) + rng.random_range(-0.5..0.5) + z0.max(-spacing);
            let (pw, ph) = (rng.random_range(0.4..0.9), rng.random_range(0.5..1.0));
            layers.push(Layer::grid(0.0, 0.0, u, 1.2, pw, ph, rng.random_range(0.1..0.95)));
            if rng.random::<f64>() < 0.5 {
                let p = rng.random_range(0.05..0.15);
                layers.push(
                    Layer::grid(p, 0.0, 0.0, 0.0, p / 2.0, 1e9, rng.random_range(0.1..0.9))
                        .rotated(rng.random_range(-1.3..1.3))
                        .within(u + 0.05, u + pw - 0.05, 1.25, 1.2 + ph - 0.05),
                );
            }
        }
        let m = b.material(wall, layers);
        // u along +z, v up from the floor.
        b.object(
            vec![SceneBuilder::quad(Vector3::new(side * hw, g, 0.0), Vector3::z(), up, [z0, z1, 0.0, height], m)],
            false,
        );
    }
    for (zz, dir) in [(z1, -1.0), (z0, 1.0)] {
        let m = b.material(
            0.6,
            vec![
                Layer::grid(0.0, 0.0, -0.6, 0.0, 1.2, 2.1, 0.25),
                Layer::grid(0.0, 0.0, -0.02, 0.0, 0.04, 2.1, 0.6),
                Layer::grid(0.0, 0.0, -1e9, 0.0, 2e9, 0.12, 0.3),
            ],
        );
        b.object(
            vec![SceneBuilder::quad(
                Vector3::new(0.0, g, zz),
                Vector3::new(dir, 0.0, 0.0),
                up,
                [-hw, hw, 0.0, height],
                m,
            )],
            false,
        );
    }
    for _ in 0..rng.random_range(2..5) {
        let s = rng.random_range(0.3..0.7);
        let x = (hw - s) * if rng.random::<bool>() { 1.0 } else { -1.0 };
        let m = b.box_material(s, rng);
        let m2 = b.box_material(s, rng);
        b.add_box(x, rng.random_range(5.0..30.0), s, s * 1.2, g, s, rng.random_range(-0.8..0.8), [m, m2, m, m2, m]);
    }
    let m = b.material(0.65, vec![Layer::grid(0.25, 0.0, 0.0, 0.0, 0.08, 1e9, 0.3).rotated(0.3)]);
    let c = Vector3::new(hw - 0.4, g - 0.9, rng.random_range(4.0..20.0));
    b.add_board(c, 1.6, 0.5, m, rng);
    b.finish(SceneKind::Corridor, g, [-0.6, 0.6, 0.0, 6.0], (-0.75, 0.75), true)
}

fn boxes<R: Rng + ?Sized>(rng: &mut R) -> Scene {
    let (g, half, height) = (1.4, 6.0, 3.2);
    let up = Vector3::new(0.0, -1.0, 0.0);
    let mut b = SceneBuilder { objects: Vec::new(), materials: Vec::new(), oblique: 0 };
    let seed = rng.random::<u64>();
    let plank = rng.random_range(0.15..0.3);
    let floor = b.material(
        0.45,
        vec![
            Layer::grid(plank, 0.0, 0.0, 0.0, plank - 0.015, 1e9, 0.55).jitter(0.2, seed),
            Layer::grid(plank, 2.4, 0.0, 0.0, 1e9, 0.015, 0.3).within(-1e9, 1e9, -1e9, 1e9),
        ],
    );
    b.object(
        vec![SceneBuilder::quad(
            Vector3::new(0.0, g, 0.0),
            Vector3::x(),
            Vector3::z(),
            [-half, half, -half, half],
            floor,
        )],
        false,
    );
    let ceiling = b.material(0.8, vec![Layer::grid(2.0, 2.0, 0.7, 0.4, 0.6, 1.2, 0.97)]);
    b.object(
        vec![SceneBuilder::quad(
            Vector3::new(0.0, g - height, 0.0),
            Vector3::x(),
            Vector3::z(),
            [-half, half, -half, half],
            ceiling,
        )],
        false,
    );
    // Four walls, facing inward; u runs along the wall, v up.
    let walls = [
        (Vector3::new(-half, g, 0.0), Vector3::z()),
        (Vector3::new(half, g, 0.0), -Vector3::z()),
        (Vector3::new(0.0, g, half), Vector3::x()),
        (Vector3::new(0.0, g, -half), -Vector3::x()),
    ];
    for (o, e1) in walls {
        let wall = rng.random_range(0.55..0.85);
        let mut layers = vec![
            Layer::grid(0.0, 0.0, -1e9, 0.0, 2e9, 0.1, wall * 0.5),
            // Shelves: horizontal boards with uprights.
            Layer::grid(0.0, 0.45, -2.0, 0.6, 3.0, 0.04, 0.25).within(-2.0, 1.0, 0.6, 2.2),
            Layer::grid(1.5, 0.0, -2.0, 0.0, 0.05, 1e9, 0.25).within(-2.0, 1.05, 0.6, 2.1),
        ];
        for _ in 0..3 {
            let u = rng.random_range(-5.0..4.0);
            let v = rng.random_range(0.6..1.8);
            let (pw, ph) = (rng.random_range(0.4..1.0), rng.random_range(0.4..0.9));
            layers.push(Layer::grid(0.0, 0.0, u, v, pw, ph, rng.random_range(0.1..0.95)));
        }
        let m = b.material(wall, layers);
        b.object(vec![SceneBuilder::quad(o, e1, up, [-half, half, 0.0, height], m)], false);
    }
    // Boxes.
    let mut placed: Vec<(f64, f64, f64)> = Vec::new();
    let n = rng.random_range(10..15);
    let mut tries = 0;
    while placed.len() < n && tries < 400 {
        tries += 1;
        let s = rng.random_range(0.35..1.1);
        let (x, z) = (rng.random_range(-half + 0.8..half - 0.8), rng.random_range(-half + 0.8..half - 0.8));
        // Keep clear of the camera region.
        if x.abs() < 1.8 && z.abs() < 1.8 {
            continue;
        }
        if placed.iter().any(|&(px, pz, ps)| (px - x).hypot(pz - z) < (ps + s) * 0.75) {
            continue;
        }
        let yaw = if rng.random::<bool>() { 0.0 } else { rng.random_range(0.15..1.4) };
        let h = s * rng.random_range(0.6..1.2);
        let mats = [
            b.box_material(s, rng),
            b.box_material(s, rng),
            b.box_material(s, rng),
            b.box_material(s, rng),
            b.box_material(s, rng),
        ];
        b.add_box(x, z, s, s * rng.random_range(0.7..1.2), g, h, yaw, mats);
        if rng.random::<f64>() < 0.35 {
            let s2 = s * rng.random_range(0.5..0.8);
            let m2 = b.box_material(s2, rng);
            let yaw2 = yaw + if rng.random::<bool>() { 0.0 } else { rng.random_range(-0.5..0.5) };
            b.add_box(x, z, s2, s2, g - h, s2 * 0.8, yaw2, [m2; 5]);
        }
        placed.push((x, z, s));
    }
    for _ in 0..2 {
        let m =
            b.material(0.6, vec![Layer::grid(0.2, 0.0, 0.0, 0.0, 0.07, 1e9, 0.2).rotated(rng.random_range(0.0..3.0))]);
        let c = Vector3::new(rng.random_range(-4.0..4.0), g - 0.6, rng.random_range(2.5..5.0));
        b.add_board(c, 1.2, 0.6, m, rng);
    }
    b.finish(SceneKind::Boxes, g, [-1.2, 1.2, -1.2, 1.2], (-std::f64::consts::PI, std::f64::consts::PI), true)
}

/// A random scene of `kind` (deterministic from the RNG state).
pub fn build_scene<R: Rng + ?Sized>(kind: SceneKind, rng: &mut R) -> Scene {
    match kind {
        SceneKind::Street => street(rng),
        SceneKind::Corridor => corridor(rng),
        SceneKind::Boxes => boxes(rng),
    }
}

impl Scene {
    /// A random camera position (eye height, metres) and yaw (radians) inside the scene's
    /// viewing region.
    pub fn random_viewpoint<R: Rng + ?Sized>(&self, rng: &mut R) -> (Vector3<f64>, f64) {
        let v = self.viewpoints;
        let p = Vector3::new(rng.random_range(v[0]..v[1]), rng.random_range(-0.2..0.2), rng.random_range(v[2]..v[3]));
        (p, rng.random_range(self.yaw_range.0..self.yaw_range.1))
    }

    /// Number of textured planar surfaces.
    pub fn surfaces(&self) -> usize {
        self.objects.iter().map(|o| o.quads.len()).sum()
    }

    /// Grey level (0..255, before noise) of the world ray `d` (unit) from `c`, with the sample
    /// footprint `angle` (radians); `None` when nothing is hit and there is no sky.
    fn shade(&self, c: &Vector3<f64>, d: &Vector3<f64>, angle: f64) -> f64 {
        const NEAR: f64 = 0.05;
        let mut best = f64::INFINITY;
        let mut hit: Option<(&Quad, f64, f64)> = None;
        for o in &self.objects {
            if o.radius.is_finite() {
                let oc = o.centre - c;
                let tca = oc.dot(d);
                let d2 = oc.norm_squared() - tca * tca;
                if d2 > o.radius * o.radius || tca + o.radius < NEAR || tca - o.radius > best {
                    continue;
                }
            }
            for q in &o.quads {
                let den = d.dot(&q.n);
                if den.abs() < 1e-12 {
                    continue;
                }
                let t = (q.o - c).dot(&q.n) / den;
                if t <= NEAR || t >= best {
                    continue;
                }
                let p = c + d * t - q.o;
                let (u, v) = (p.dot(&q.e1), p.dot(&q.e2));
                if u < q.range[0] || u > q.range[1] || v < q.range[2] || v > q.range[3] {
                    continue;
                }
                best = t;
                hit = Some((q, u, v));
            }
        }
        match hit {
            Some((q, u, v)) => {
                let cos = d.dot(&q.n).abs().max(0.08);
                let r = 0.5 * best * angle / cos;
                let a = self.materials[q.material].albedo(u, v, r.max(1e-6));
                let n = if d.dot(&q.n) > 0.0 { -q.n } else { q.n };
                let light = self.ambient + (1.0 - self.ambient) * n.dot(&self.sun).max(0.0);
                255.0 * (0.04 + 0.9 * a * light)
            }
            None if self.sky => 205.0 + 30.0 * (-d.y).clamp(0.0, 1.0),
            None => 20.0,
        }
    }
}

/// Render `scene` through `camera` (any calib-core model: pinhole, simple radial, division,
/// UCM, ...) at world position `position` with rotation `camera_from_world` (see
/// [`camera_from_world`]): every sample of a `supersampling²` grid per pixel is lifted to its
/// ray with the camera's exact `lift`, intersected with the nearest surface, and shaded from
/// its procedural texture (box-filtered over the sample footprint, so distant patterns do not
/// alias), with a fixed sun and ambient light per surface orientation; the samples are
/// averaged, Gaussian sensor noise added and the result quantised to 8 bits. Pixels whose
/// ray the model cannot lift are black.
pub fn render_scene<R: Rng + ?Sized>(
    scene: &Scene,
    camera: &Camera,
    camera_from_world: &nalgebra::Matrix3<f64>,
    position: &Vector3<f64>,
    settings: &RenderSettings,
    rng: &mut R,
) -> Vec<u8> {
    let (w, h) = (settings.width, settings.height);
    let ss = settings.supersampling.max(1);
    let world_from_camera = camera_from_world.transpose();
    let f = camera.pinhole().fy.abs().max(1e-9);
    let angle = 1.0 / (f * ss as f64);
    let mut out = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            let mut n = 0usize;
            for sy in 0..ss {
                for sx in 0..ss {
                    let px = Vector2::new(
                        x as f64 - 0.5 + (sx as f64 + 0.5) / ss as f64,
                        y as f64 - 0.5 + (sy as f64 + 0.5) / ss as f64,
                    );
                    n += 1;
                    let Some(ray) = camera.lift(&px) else { continue };
                    let nr = ray.norm();
                    if !(nr > 0.0 && nr.is_finite()) {
                        continue;
                    }
                    let d = world_from_camera * (ray / nr);
                    acc += scene.shade(position, &d, angle);
                }
            }
            let mut v = acc / n as f64;
            if settings.noise_sigma > 0.0 {
                let e: f64 = StandardNormal.sample(rng);
                v += e * settings.noise_sigma;
            }
            out[y * w + x] = v.round().clamp(0.0, 255.0) as u8;
        }
    }
    out
}

/// One rendered view with its ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderedView {
    /// 8-bit grey image, row major.
    pub image: Vec<u8>,
    /// Roll, radians.
    pub roll: f64,
    /// Pitch, radians.
    pub pitch: f64,
    /// Yaw, radians.
    pub yaw: f64,
    /// Camera position in the scene, metres.
    pub position: Vector3<f64>,
    /// Unit up direction in the camera frame (gravity is its negative).
    pub up_in_camera: Vector3<f64>,
}

/// Render `scene` from a random viewpoint of the scene with the given roll and pitch.
pub fn render_view<R: Rng + ?Sized>(
    scene: &Scene,
    camera: &Camera,
    roll: f64,
    pitch: f64,
    settings: &RenderSettings,
    rng: &mut R,
) -> RenderedView {
    let (position, yaw) = scene.random_viewpoint(rng);
    let r = camera_from_world(roll, pitch, yaw);
    let image = render_scene(scene, camera, &r, &position, settings, rng);
    RenderedView { image, roll, pitch, yaw, position, up_in_camera: up_from_roll_pitch(roll, pitch) }
}

/// Largest yaw of [`render_view_any_yaw`], radians (just short of ±90°, where a corridor
/// camera faces a side wall squarely).
pub const ANY_YAW_MAX_RAD: f64 = 1.55;

/// Render `scene` from a random viewpoint of the scene at any yaw (±[`ANY_YAW_MAX_RAD`], not the
/// scene's own yaw range), a uniform roll within ±`max_roll` and pitch within ±`max_pitch`
/// (radians): weak and adversarial single views, e.g. a corridor camera facing a side wall.
pub fn render_view_any_yaw<R: Rng + ?Sized>(
    scene: &Scene,
    camera: &Camera,
    max_roll: f64,
    max_pitch: f64,
    settings: &RenderSettings,
    rng: &mut R,
) -> RenderedView {
    let (position, _) = scene.random_viewpoint(rng);
    let yaw = rng.random_range(-ANY_YAW_MAX_RAD..ANY_YAW_MAX_RAD);
    let roll = rng.random_range(-max_roll..max_roll);
    let pitch = rng.random_range(-max_pitch..max_pitch);
    let r = camera_from_world(roll, pitch, yaw);
    let image = render_scene(scene, camera, &r, &position, settings, rng);
    RenderedView { image, roll, pitch, yaw, position, up_in_camera: up_from_roll_pitch(roll, pitch) }
}

/// `per_scene` views at any yaw ([`render_view_any_yaw`], default render settings) of each
/// scene of `kind` built from the seeds `seeds` (one ChaCha8 stream per seed: the scene, then
/// its views), with the seed of each: the weak-single-view study and its regression test.
pub fn any_yaw_views<'a>(
    kind: SceneKind,
    seeds: std::ops::Range<u64>,
    per_scene: usize,
    camera: &'a Camera,
    max_roll: f64,
    max_pitch: f64,
) -> impl Iterator<Item = (u64, RenderedView)> + 'a {
    use rand::SeedableRng;
    seeds.flat_map(move |seed| {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let scene = build_scene(kind, &mut rng);
        let settings = RenderSettings::default();
        (0..per_scene)
            .map(|_| (seed, render_view_any_yaw(&scene, camera, max_roll, max_pitch, &settings, &mut rng)))
            .collect::<Vec<_>>()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn noiseless_fields_are_unit_and_consistent_with_the_camera() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for kind in
            [FieldCameraKind::Pinhole, FieldCameraKind::SimpleRadial, FieldCameraKind::Division, FieldCameraKind::Ucm]
        {
            let sc = random_scene(kind, 2, 640, 480, &mut rng);
            let f = sc.fields(80, 60, &FieldNoise::none(), &mut rng);
            assert_eq!(f.len(), 2);
            let valid = f[0].up_confidence.iter().filter(|&&c| c > 0.0).count();
            assert_eq!(valid, 80 * 60, "{kind:?}: every pixel is in the domain by construction");
            // Centre pixel latitude equals the pitch for every model (ray on the optical axis
            // up to half a field pixel).
            let i = 30 * 80 + 40;
            let lat = f[0].latitude[i] as f64;
            assert!((lat - sc.roll_pitch[0].1).abs() < 0.05, "{kind:?} {lat} vs {}", sc.roll_pitch[0].1);
            for u in &f[0].up {
                assert!(((u[0] * u[0] + u[1] * u[1]).sqrt() - 1.0).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn rotation_maps_world_up_to_the_camera_up_and_renders_lines() {
        let r = camera_from_world(0.2, -0.3, 1.0);
        assert!((r * Vector3::new(0.0, -1.0, 0.0) - up_from_roll_pitch(0.2, -0.3)).norm() < 1e-12);
        let cam: Camera = Pinhole { fx: 400.0, fy: 400.0, cx: 159.5, cy: 119.5 }.into();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let img = render_manhattan(&cam, &r, 320, 240, 30, &mut rng);
        let ink = img.iter().filter(|&&v| v < 100).count();
        // 30 lines of 2-px strokes cover a few percent of the image.
        assert!(ink > 1000 && ink < 320 * 240 / 3, "{ink} ink pixels");
    }

    #[test]
    fn rendered_scenes_are_deterministic_textured_and_imaged_through_the_model() {
        let pin = Pinhole { fx: 200.0, fy: 200.0, cx: 79.5, cy: 59.5 };
        let settings = RenderSettings { width: 160, height: 120, supersampling: 2, noise_sigma: 2.0 };
        for kind in [SceneKind::Street, SceneKind::Corridor, SceneKind::Boxes] {
            let render = |cam: &Camera, seed: u64| {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let scene = build_scene(kind, &mut rng);
                assert!(scene.surfaces() > 10 && scene.oblique_surfaces > 0, "{kind:?}");
                render_view(&scene, cam, 0.05, 0.2, &settings, &mut rng).image
            };
            let a = render(&pin.into(), 5);
            assert_eq!(a, render(&pin.into(), 5), "{kind:?}: same seed, same image");
            // Textured: the grey levels spread far beyond the 2-level sensor noise.
            let mean = a.iter().map(|&v| v as f64).sum::<f64>() / a.len() as f64;
            let sd = (a.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / a.len() as f64).sqrt();
            assert!(sd > 15.0, "{kind:?}: grey-level sd {sd}");
            // A distorted model images the same scene differently (same viewpoint draw).
            let d: Camera = Division { k_matrix: pin, lambda: -0.25 }.into();
            let b = render(&d, 5);
            let diff = a.iter().zip(&b).filter(|(x, y)| (**x as i32 - **y as i32).abs() > 20).count();
            // Measured: 276 (boxes, a plain wall fills much of the view) and more; bound 1 %.
            assert!(diff > a.len() / 100, "{kind:?}: {diff} pixels differ");
        }
    }
}
