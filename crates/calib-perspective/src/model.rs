//! Per-pixel perspective fields of the four solver models with their Jacobians w.r.t. the
//! tangent update of the up direction (δ1, δ2) and the intrinsics (ℓ = log f, k), spec §3.2
//! and §4.4. All quantities are in normalised units `m_d = (p − c)/f`.
use nalgebra::{Matrix3x2, Vector3};

/// Which camera model the solver fits (shared over all views).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldModel {
    /// Pinhole: intrinsics (f).
    Pinhole,
    /// One-parameter Brown radial `m_d = m(1 + k|m|²)`: intrinsics (f, k).
    SimpleRadial,
    /// One-parameter division, ray `(m_d, 1 + k|m_d|²)`: intrinsics (f, k).
    Division,
    /// Unified camera model with ξ = k >= 0: intrinsics (f, ξ).
    Ucm,
}

impl FieldModel {
    /// Number of shared intrinsic parameters (1 or 2).
    pub fn num_intrinsics(self) -> usize {
        match self {
            FieldModel::Pinhole => 1,
            _ => 2,
        }
    }

    /// Range the distortion parameter is clamped to during the solve (GeoCalib's ranges).
    pub fn distortion_range(self) -> (f64, f64) {
        match self {
            FieldModel::Pinhole => (0.0, 0.0),
            FieldModel::SimpleRadial => (-0.7, 0.7),
            FieldModel::Division => (-3.0, 3.0),
            FieldModel::Ucm => (0.0, 2.0),
        }
    }

    /// Name as in calib-core's camera models.
    pub fn name(self) -> &'static str {
        match self {
            FieldModel::Pinhole => "pinhole",
            FieldModel::SimpleRadial => "simple_radial",
            FieldModel::Division => "division",
            FieldModel::Ucm => "ucm",
        }
    }
}

/// Up direction `u` with its tangent basis, precomputed once per view and iteration.
#[derive(Debug, Clone, Copy)]
pub(crate) struct UpFrame {
    pub u: Vector3<f64>,
    /// Columns of the tangent basis B(u).
    pub bc: [[f64; 3]; 2],
}

impl UpFrame {
    pub fn new(u: Vector3<f64>, b: &Matrix3x2<f64>) -> Self {
        Self { u, bc: [[b[(0, 0)], b[(1, 0)], b[(2, 0)]], [b[(0, 1)], b[(1, 1)], b[(2, 1)]]] }
    }
}

/// Model field at one pixel; Jacobian columns are (δ1, δ2, ℓ, k).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct PixelField {
    /// Unit up direction (image).
    pub up: [f64; 2],
    /// Sine of the latitude.
    pub sin_lat: f64,
    /// d up / d (δ1, δ2, ℓ, k), rows x and y.
    pub j_up: [[f64; 4]; 2],
    /// d sin_lat / d (δ1, δ2, ℓ, k).
    pub j_lat: [f64; 4],
}

/// Newton iterations of the Brown radius inverse; 5 reach 1e-12 inside 0.95 of the fold
/// radius (spec §2.2), 8 leave margin.
pub(crate) const BROWN_NEWTON_ITERATIONS: usize = 8;

/// Pixels whose unnormalised up vector is shorter than this (normalised units) are dropped:
/// the up direction is undefined at the images of zenith and nadir.
const MIN_UP_NORM: f64 = 1e-6;

/// The UCM's unit bearing `b` of the normalised point `(x, y)` (pixel offset over f) with
/// parameter ξ, and the quantities its derivatives need; `None` outside the model's domain.
#[derive(Debug, Clone, Copy)]
pub(crate) struct UcmBearing {
    pub b: [f64; 3],
    r2: f64,
    s: f64,
    fac: f64,
}

impl UcmBearing {
    #[inline(always)]
    pub(crate) fn new(x: f64, y: f64, xi: f64) -> Option<Self> {
        let r2 = x * x + y * y;
        let arg = 1.0 + (1.0 - xi * xi) * r2;
        if arg <= 1e-12 {
            return None;
        }
        let s = arg.sqrt();
        let fac = (xi + s) / (1.0 + r2);
        Some(Self { b: [fac * x, fac * y, fac - xi], r2, s, fac })
    }

    /// `db/dℓ` (ℓ = ln f, which scales `(x, y)` by `e^{−ℓ}`) and `db/dξ`.
    #[inline(always)]
    pub(crate) fn derivatives(&self, x: f64, y: f64, xi: f64) -> [[f64; 3]; 2] {
        let Self { r2, s, fac, .. } = *self;
        let dfac_dr2 = ((1.0 - xi * xi) / (2.0 * s) - fac) / (1.0 + r2);
        let gl = -(fac + 2.0 * r2 * dfac_dr2);
        let dfac_dxi = (1.0 - xi * r2 / s) / (1.0 + r2);
        [[gl * x, gl * y, -2.0 * r2 * dfac_dr2], [dfac_dxi * x, dfac_dxi * y, dfac_dxi - 1.0]]
    }
}

#[inline]
fn dot3(a: &[f64; 3], b: &Vector3<f64>) -> f64 {
    a[0] * b.x + a[1] * b.y + a[2] * b.z
}

/// Evaluate the field at normalised offset `(x, y) = (p − c)/f`. `jac = false` skips the
/// Jacobians. `None` where the pixel is outside the model's domain or the up vector is
/// undefined.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // indices mirror the matrix formulas of the spec
pub(crate) fn eval_pixel(model: FieldModel, x: f64, y: f64, k: f64, fr: &UpFrame, jac: bool) -> Option<PixelField> {
    let u = &fr.u;
    let (ux, uy, uz) = (u.x, u.y, u.z);
    let mut out = PixelField::default();
    // v: unnormalised up; dv: columns (δ1, δ2, ℓ, k) of d v.
    let v: [f64; 2];
    let mut dv = [[0.0f64; 4]; 2];
    match model {
        FieldModel::Pinhole | FieldModel::SimpleRadial => {
            let (mx, my, r2, d, dm) = if model == FieldModel::Pinhole {
                let r2 = x * x + y * y;
                (x, y, r2, [[1.0, 0.0], [0.0, 1.0]], [[-x, -y], [0.0, 0.0]])
            } else {
                let rd = (x * x + y * y).sqrt();
                let mut r = rd;
                if k < 0.0 {
                    // Monotone only for r < 1/sqrt(-3k): r_d < (2/3)/sqrt(-3k).
                    let rmax = 1.0 / (-3.0 * k).sqrt();
                    if rd >= 2.0 / 3.0 * rmax {
                        return None;
                    }
                }
                for _ in 0..BROWN_NEWTON_ITERATIONS {
                    r -= (r + k * r * r * r - rd) / (1.0 + 3.0 * k * r * r);
                }
                let s = if rd > 0.0 { r / rd } else { 1.0 };
                let (mx, my) = (x * s, y * s);
                let r2 = r * r;
                let a = 1.0 + k * r2;
                let d = [[a + 2.0 * k * mx * mx, 2.0 * k * mx * my], [2.0 * k * mx * my, a + 2.0 * k * my * my]];
                let den = 1.0 + 3.0 * k * r2;
                let fl = -a / den;
                let fk = -r2 / den;
                (mx, my, r2, d, [[mx * fl, my * fl], [mx * fk, my * fk]])
            };
            let wx = ux - uz * mx;
            let wy = uy - uz * my;
            v = [d[0][0] * wx + d[0][1] * wy, d[1][0] * wx + d[1][1] * wy];
            let nx = (r2 + 1.0).sqrt();
            let inv = 1.0 / nx;
            let b = [mx * inv, my * inv, inv];
            out.sin_lat = dot3(&b, u);
            if jac {
                // dv/du = D [I | −m]
                let a = [
                    [d[0][0], d[0][1], -(d[0][0] * mx + d[0][1] * my)],
                    [d[1][0], d[1][1], -(d[1][0] * mx + d[1][1] * my)],
                ];
                for c in 0..2 {
                    let bc = &fr.bc[c];
                    for (row, ar) in a.iter().enumerate() {
                        dv[row][c] = ar[0] * bc[0] + ar[1] * bc[1] + ar[2] * bc[2];
                    }
                    out.j_lat[c] = b[0] * bc[0] + b[1] * bc[1] + b[2] * bc[2];
                }
                for (idx, dmi) in dm.iter().enumerate() {
                    let dk = if idx == 1 { 1.0 } else { 0.0 };
                    let (dmx, dmy) = (dmi[0], dmi[1]);
                    let mdm = mx * dmx + my * dmy;
                    // dD = (r²dk + 2k m·dm) I + 2dk m mᵀ + 2k(dm mᵀ + m dmᵀ)
                    let s0 = r2 * dk + 2.0 * k * mdm;
                    let dd = [
                        [
                            s0 + 2.0 * dk * mx * mx + 4.0 * k * dmx * mx,
                            2.0 * dk * mx * my + 2.0 * k * (dmx * my + mx * dmy),
                        ],
                        [
                            2.0 * dk * mx * my + 2.0 * k * (dmy * mx + my * dmx),
                            s0 + 2.0 * dk * my * my + 4.0 * k * dmy * my,
                        ],
                    ];
                    for row in 0..2 {
                        dv[row][2 + idx] = dd[row][0] * wx + dd[row][1] * wy - uz * (d[row][0] * dmx + d[row][1] * dmy);
                    }
                    // d sinφ = (u − sinφ b)·dX / |X|, dX = (dm, 0).
                    out.j_lat[2 + idx] = ((ux - out.sin_lat * b[0]) * dmx + (uy - out.sin_lat * b[1]) * dmy) * inv;
                }
            }
        }
        FieldModel::Division => {
            let rd2 = x * x + y * y;
            let q = 1.0 - k * rd2;
            if q <= 0.0 {
                return None;
            }
            let s = x * ux + y * uy;
            let z3 = (uz - 2.0 * k * s) / q;
            v = [ux - z3 * x, uy - z3 * y];
            let zx = 1.0 + k * rd2;
            let nx = (rd2 + zx * zx).sqrt();
            let inv = 1.0 / nx;
            let b = [x * inv, y * inv, zx * inv];
            out.sin_lat = dot3(&b, u);
            if jac {
                // dv/du = [I + (2k/q) m mᵀ | −m/q]
                let g = 2.0 * k / q;
                let a = [[1.0 + g * x * x, g * x * y, -x / q], [g * x * y, 1.0 + g * y * y, -y / q]];
                for c in 0..2 {
                    let bc = &fr.bc[c];
                    for (row, ar) in a.iter().enumerate() {
                        dv[row][c] = ar[0] * bc[0] + ar[1] * bc[1] + ar[2] * bc[2];
                    }
                    out.j_lat[c] = b[0] * bc[0] + b[1] * bc[1] + b[2] * bc[2];
                }
                let cl = z3 - 2.0 * k * (s - z3 * rd2) / q;
                let ck = -(z3 * rd2 - 2.0 * s) / q;
                dv[0][2] = cl * x;
                dv[1][2] = cl * y;
                dv[0][3] = ck * x;
                dv[1][3] = ck * y;
                let su = out.sin_lat;
                let t = [ux - su * b[0], uy - su * b[1], uz - su * b[2]];
                // dX/dℓ = (−x, −y, −2k r²), dX/dk = (0, 0, r²)
                out.j_lat[2] = (-t[0] * x - t[1] * y - t[2] * 2.0 * k * rd2) * inv;
                out.j_lat[3] = t[2] * rd2 * inv;
            }
        }
        FieldModel::Ucm => {
            let xi = k;
            let ub = UcmBearing::new(x, y, xi)?;
            let b = ub.b;
            let bu = dot3(&b, u);
            out.sin_lat = bu;
            let den = xi + b[2];
            let e = xi * bu + uz;
            v = [den * ux - b[0] * e, den * uy - b[1] * e];
            if jac {
                // dv/du = den [I | 0] − b_xy (ξ bᵀ + e_zᵀ)
                let a = [
                    [den - b[0] * xi * b[0], -b[0] * xi * b[1], -b[0] * (xi * b[2] + 1.0)],
                    [-b[1] * xi * b[0], den - b[1] * xi * b[1], -b[1] * (xi * b[2] + 1.0)],
                ];
                for c in 0..2 {
                    let bc = &fr.bc[c];
                    for (row, ar) in a.iter().enumerate() {
                        dv[row][c] = ar[0] * bc[0] + ar[1] * bc[1] + ar[2] * bc[2];
                    }
                    out.j_lat[c] = b[0] * bc[0] + b[1] * bc[1] + b[2] * bc[2];
                }
                let [db_dl, db_dxi] = ub.derivatives(x, y, xi);
                for (idx, (db, dxi)) in [(db_dl, 0.0), (db_dxi, 1.0)].iter().enumerate() {
                    let dbu = dot3(db, u);
                    let de = dxi * bu + xi * dbu;
                    let dden = dxi + db[2];
                    dv[0][2 + idx] = dden * ux - db[0] * e - b[0] * de;
                    dv[1][2 + idx] = dden * uy - db[1] * e - b[1] * de;
                    out.j_lat[2 + idx] = dbu;
                }
            }
        }
    }
    let nv = (v[0] * v[0] + v[1] * v[1]).sqrt();
    if nv.is_nan() || nv <= MIN_UP_NORM {
        return None;
    }
    let inv = 1.0 / nv;
    let (ox, oy) = (v[0] * inv, v[1] * inv);
    out.up = [ox, oy];
    if jac {
        // N(v) = (I − û ûᵀ)/|v|
        let n = [[(1.0 - ox * ox) * inv, -ox * oy * inv], [-ox * oy * inv, (1.0 - oy * oy) * inv]];
        for c in 0..4 {
            out.j_up[0][c] = n[0][0] * dv[0][c] + n[0][1] * dv[1][c];
            out.j_up[1][c] = n[1][0] * dv[0][c] + n[1][1] * dv[1][c];
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sphere::{sphere_plus, tangent_basis};
    use calib_core::camera::{Camera, Division, Pinhole, SimpleRadial, Ucm, field_at, up_from_roll_pitch};
    use nalgebra::{Vector2, Vector3};

    fn frame(u: Vector3<f64>) -> UpFrame {
        UpFrame::new(u, &tangent_basis(&u))
    }

    fn eval_at(
        model: FieldModel,
        px: (f64, f64),
        c: (f64, f64),
        l: f64,
        k: f64,
        u: Vector3<f64>,
    ) -> Option<PixelField> {
        let f = l.exp();
        eval_pixel(model, (px.0 - c.0) / f, (px.1 - c.1) / f, k, &frame(u), true)
    }

    const CASES: [(FieldModel, f64); 5] = [
        (FieldModel::Pinhole, 0.0),
        (FieldModel::SimpleRadial, -0.15),
        (FieldModel::SimpleRadial, 0.2),
        (FieldModel::Division, -0.3),
        (FieldModel::Ucm, 0.7),
    ];

    #[test]
    fn fields_equal_the_generic_camera_model_fields() {
        let (w, h, f) = (80.0, 60.0, 55.0);
        let c = ((w - 1.0) / 2.0, (h - 1.0) / 2.0);
        let u = up_from_roll_pitch(0.3, 0.5);
        for (model, k) in CASES {
            let pin = Pinhole::new(f, f, c.0, c.1).unwrap();
            let cam: Camera = match model {
                FieldModel::Pinhole => pin.into(),
                FieldModel::SimpleRadial => SimpleRadial::new(pin, k).unwrap().into(),
                FieldModel::Division => Division::new(pin, k).unwrap().into(),
                FieldModel::Ucm => Ucm::new(pin, k).unwrap().into(),
            };
            let mut n = 0;
            for yy in (0..60).step_by(7) {
                for xx in (0..80).step_by(7) {
                    let px = (xx as f64, yy as f64);
                    let Some(a) = eval_at(model, px, c, f.ln(), k, u) else { continue };
                    let g = field_at(&cam, &Vector2::new(px.0, px.1), &u).unwrap();
                    assert!((Vector2::new(a.up[0], a.up[1]) - g.up).norm() < 1e-9, "{model:?}");
                    assert!((a.sin_lat - g.latitude.sin()).abs() < 1e-12);
                    n += 1;
                }
            }
            assert!(n > 80);
        }
    }

    #[test]
    fn jacobians_match_central_differences() {
        let c = (39.5, 29.5);
        let u0 = up_from_roll_pitch(-0.2, 0.4);
        for (model, k) in CASES {
            let l = 50.0f64.ln();
            for px in [(3.0, 2.0), (70.0, 50.0), (40.0, 10.0), (12.0, 55.0)] {
                let a = eval_at(model, px, c, l, k, u0).unwrap();
                let h = 1e-6;
                for col in 0..4 {
                    if col == 3 && model == FieldModel::Pinhole {
                        continue;
                    }
                    let at = |s: f64| {
                        let (mut uu, mut ll, mut kk) = (u0, l, k);
                        match col {
                            0 => uu = sphere_plus(&u0, &Vector2::new(s, 0.0)),
                            1 => uu = sphere_plus(&u0, &Vector2::new(0.0, s)),
                            2 => ll += s,
                            _ => kk += s,
                        }
                        eval_at(model, px, c, ll, kk, uu).unwrap()
                    };
                    let (p, m) = (at(h), at(-h));
                    for r in 0..2 {
                        let num = (p.up[r] - m.up[r]) / (2.0 * h);
                        assert!(
                            (num - a.j_up[r][col]).abs() < 1e-6,
                            "{model:?} up[{r}] col {col}: {num} vs {}",
                            a.j_up[r][col]
                        );
                    }
                    let num = (p.sin_lat - m.sin_lat) / (2.0 * h);
                    assert!((num - a.j_lat[col]).abs() < 1e-6, "{model:?} lat col {col}: {num} vs {}", a.j_lat[col]);
                }
            }
        }
    }
}
