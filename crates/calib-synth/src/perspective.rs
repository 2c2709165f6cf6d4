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
}
