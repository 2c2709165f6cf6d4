//! Shared-grid kernel for every model (spec §4.4), the hot path of every LM iteration.
//!
//! With shared intrinsics every view of one field resolution has the same pixel grid, and
//! the unnormalised up field and the latitude are *linear* in the up direction `u`:
//! `v = M(p; ℓ, k)·u`, `sin φ = b(p; ℓ, k)·u`, with `∂v/∂θ = (∂M/∂θ)·u` and
//! `∂ sin φ/∂θ = (∂b/∂θ)·u` for θ ∈ {ℓ, k}. `M`, `b` and their derivatives (the lift of
//! the pixel and its derivatives, including the Newton inverse of the Brown model) depend
//! only on the intrinsics: they are computed once per tile of pixels and iteration, and
//! every view then does only the gravity-dependent part: a few dot products, the
//! normalisation of `v`, the robust weights and the sums.
//!
//! The up residual's Gauss–Newton term is rank one (spec §4.1): with `t = (−û_y, û_x)`,
//! `∂û = t tᵀ ∂v/|v|`, so its Jacobian is `t ⊗ s` with the single row `s = tᵀ(∂v/∂θ)/|v|`
//! and `JᵀJ = s sᵀ`, `Jᵀr = s·(tᵀr)`: one row per pixel instead of two. The pinhole's lift
//! has constant entries (`M = [I | −m]`) that its pass does not load.
//!
//! The per-view pass is branch-free over plain `f64` tile arrays (the compiler vectorises
//! it); the sums use explicit lanes so they vectorise too. The order of the additions
//! differs from the scalar kernel (reassociation: relative differences ~1e-15 of the sum of
//! the absolute terms).
use super::FieldModel;
use super::vmath::ln_1p;
use crate::fields::Dense;
use crate::model::{UcmBearing, UpFrame};

/// Pixels per tile (tile buffers stay in L1/L2).
pub(crate) const TILE: usize = 64;
/// Lanes of the sums.
const L: usize = 2;

/// Same threshold as `model::MIN_UP_NORM`.
const MIN_UP_NORM: f64 = 1e-6;

/// Constants of one pass (per-view settings are the same for every view).
#[derive(Debug, Clone, Copy)]
pub(crate) struct GridPass {
    pub model: FieldModel,
    pub inv_f: f64,
    pub k: f64,
    pub iu2: f64,
    pub il2: f64,
    /// `√il2`, 1/σ of the latitude.
    pub inv_sl: f64,
    /// Huber threshold (∞ for the trivial loss) and its square.
    pub hk: f64,
    pub hk2: f64,
    /// Cauchy scale (with `CAUCHY`).
    pub cauchy_c: f64,
    pub out_up: f64,
    pub out_lat: f64,
    pub use_up: bool,
    pub use_lat: bool,
}

/// Sums of one view (upper triangle of `h`).
#[derive(Debug, Default, Clone, Copy)]
pub(crate) struct GridSums {
    pub cost: f64,
    pub used: usize,
    pub h: [[f64; 4]; 4],
    pub g: [f64; 4],
}

/// Lift coefficients of one tile (structure of arrays): `m[r][c]` is `M`, `dm[θ][r][c]`
/// its derivatives, `b` the unit ray and `db[θ]` its derivatives; `valid` 1 or 0.
struct LiftTile {
    m: [[[f64; TILE]; 3]; 2],
    dm: [[[[f64; TILE]; 3]; 2]; 2],
    b: [[f64; TILE]; 3],
    db: [[[f64; TILE]; 3]; 2],
    valid: [f64; TILE],
}

/// Per-pixel outputs of one view on one tile.
struct ViewTile {
    cost: [f64; TILE],
    used: [f64; TILE],
    // Jacobian rows (δ1, δ2, ℓ, k) of the up residual across the predicted direction (the
    // up term is rank one, spec §4.1) and of the latitude, and the weighted copies.
    j: [[[f64; TILE]; 4]; 2],
    wj: [[[f64; TILE]; 4]; 2],
    // The matching residuals: across-direction up component and latitude.
    r: [[f64; TILE]; 2],
    // Squared scaled residuals and switches for the Cauchy cost.
    qu: [f64; TILE],
    ql: [f64; TILE],
    cu: [f64; TILE],
    cl: [f64; TILE],
}

/// Lift coefficients at one normalised offset; `None` outside the model's domain.
#[derive(Debug, Clone, Copy, Default)]
struct Lift {
    m: [[f64; 3]; 2],
    dm: [[[f64; 3]; 2]; 2],
    b: [f64; 3],
    db: [[f64; 3]; 2],
}

/// `db = (dX − b (b·dX))/|X|`: derivative of the unit ray `b = X/|X|`.
#[inline]
fn dunit(b: &[f64; 3], dx: &[f64; 3], inv_norm: f64) -> [f64; 3] {
    let bd = b[0] * dx[0] + b[1] * dx[1] + b[2] * dx[2];
    [(dx[0] - b[0] * bd) * inv_norm, (dx[1] - b[1] * bd) * inv_norm, (dx[2] - b[2] * bd) * inv_norm]
}

/// Brown / pinhole coefficients: `v = D(m)(u_xy − u_z m)`, so `M = [D | −D m]` and
/// `∂M = [∂D | −(∂D m + D ∂m)]`; the ray is `(m, 1)/|·|`.
#[inline]
#[allow(clippy::needless_range_loop)] // indices mirror the matrix formulas
fn lift_brown(mx: f64, my: f64, dm: [[f64; 2]; 2], dd: [[[f64; 2]; 2]; 2], d: [[f64; 2]; 2]) -> Lift {
    let r2 = mx * mx + my * my;
    let mut out = Lift::default();
    for row in 0..2 {
        out.m[row] = [d[row][0], d[row][1], -(d[row][0] * mx + d[row][1] * my)];
        for t in 0..2 {
            let (dmx, dmy) = (dm[t][0], dm[t][1]);
            let ddr = dd[t][row];
            out.dm[t][row] = [ddr[0], ddr[1], -(ddr[0] * mx + ddr[1] * my) - (d[row][0] * dmx + d[row][1] * dmy)];
        }
    }
    let inv = 1.0 / (r2 + 1.0).sqrt();
    out.b = [mx * inv, my * inv, inv];
    for t in 0..2 {
        out.db[t] = dunit(&out.b, &[dm[t][0], dm[t][1], 0.0], inv);
    }
    out
}

#[inline(always)]
fn lift(model: FieldModel, x: f64, y: f64, k: f64) -> Option<Lift> {
    match model {
        FieldModel::Pinhole => {
            let z = [[0.0; 2]; 2];
            Some(lift_brown(x, y, [[-x, -y], [0.0, 0.0]], [z, z], [[1.0, 0.0], [0.0, 1.0]]))
        }
        FieldModel::SimpleRadial => {
            let rd = (x * x + y * y).sqrt();
            if k < 0.0 && rd >= 2.0 / 3.0 / (-3.0 * k).sqrt() {
                return None;
            }
            let mut r = rd;
            for _ in 0..crate::model::BROWN_NEWTON_ITERATIONS {
                r -= (r + k * r * r * r - rd) / (1.0 + 3.0 * k * r * r);
            }
            let s = if rd > 0.0 { r / rd } else { 1.0 };
            let (mx, my) = (x * s, y * s);
            let r2 = r * r;
            let a = 1.0 + k * r2;
            let d = [[a + 2.0 * k * mx * mx, 2.0 * k * mx * my], [2.0 * k * mx * my, a + 2.0 * k * my * my]];
            let den = 1.0 + 3.0 * k * r2;
            let (fl, fk) = (-a / den, -r2 / den);
            let dm = [[mx * fl, my * fl], [mx * fk, my * fk]];
            let mut dd = [[[0.0; 2]; 2]; 2];
            for (t, dmi) in dm.iter().enumerate() {
                let dk = if t == 1 { 1.0 } else { 0.0 };
                let (dmx, dmy) = (dmi[0], dmi[1]);
                // dD = (r²dk + 2k m·dm) I + 2dk m mᵀ + 2k(dm mᵀ + m dmᵀ)
                let s0 = r2 * dk + 2.0 * k * (mx * dmx + my * dmy);
                let off = 2.0 * dk * mx * my + 2.0 * k * (dmx * my + mx * dmy);
                dd[t] = [
                    [s0 + 2.0 * dk * mx * mx + 4.0 * k * dmx * mx, off],
                    [off, s0 + 2.0 * dk * my * my + 4.0 * k * dmy * my],
                ];
            }
            Some(lift_brown(mx, my, dm, dd, d))
        }
        FieldModel::Division => {
            // v = (I + g m mᵀ) u_xy − (m/q) u_z, g = 2k/q, q = 1 − k r²; ray (m, 1 + k r²).
            let rd2 = x * x + y * y;
            let q = 1.0 - k * rd2;
            if q <= 0.0 {
                return None;
            }
            let iq = 1.0 / q;
            let g = 2.0 * k * iq;
            let (xx, xy, yy) = (x * x, x * y, y * y);
            let mut out =
                Lift { m: [[1.0 + g * xx, g * xy, -x * iq], [g * xy, 1.0 + g * yy, -y * iq]], ..Lift::default() };
            // ∂/∂ℓ: m → −m, q' = 2k r²; ∂/∂k: q' = −r².
            let gl = -g * g * rd2 - 2.0 * g;
            let zl = (1.0 + k * rd2) * iq * iq;
            let gk = 2.0 * iq * iq;
            let zk = -rd2 * iq * iq;
            out.dm[0] = [[gl * xx, gl * xy, x * zl], [gl * xy, gl * yy, y * zl]];
            out.dm[1] = [[gk * xx, gk * xy, x * zk], [gk * xy, gk * yy, y * zk]];
            let zx = 1.0 + k * rd2;
            let inv = 1.0 / (rd2 + zx * zx).sqrt();
            out.b = [x * inv, y * inv, zx * inv];
            out.db[0] = dunit(&out.b, &[-x, -y, -2.0 * k * rd2], inv);
            out.db[1] = dunit(&out.b, &[0.0, 0.0, rd2], inv);
            Some(out)
        }
        FieldModel::Ucm => {
            // v = den u_xy − b_xy (ξ bᵀu + u_z), den = ξ + b_z.
            let xi = k;
            let ub = UcmBearing::new(x, y, xi)?;
            let b = ub.b;
            let den = xi + b[2];
            let mut out = Lift { b, ..Lift::default() };
            for row in 0..2 {
                let e = [f64::from(u8::from(row == 0)), f64::from(u8::from(row == 1))];
                out.m[row] =
                    [den * e[0] - b[row] * xi * b[0], den * e[1] - b[row] * xi * b[1], -b[row] * (xi * b[2] + 1.0)];
            }
            out.db = ub.derivatives(x, y, xi);
            for t in 0..2 {
                let dxi = if t == 1 { 1.0 } else { 0.0 };
                let db = out.db[t];
                let dden = dxi + db[2];
                for row in 0..2 {
                    let e = [f64::from(u8::from(row == 0)), f64::from(u8::from(row == 1)), 0.0];
                    for c in 0..3 {
                        let ez = if c == 2 { 1.0 } else { 0.0 };
                        out.dm[t][row][c] =
                            dden * e[c] - db[row] * (xi * b[c] + ez) - b[row] * (dxi * b[c] + xi * db[c]);
                    }
                }
            }
            Some(out)
        }
    }
}

/// Every coefficient the kernel reads is finite (`0·x` is NaN exactly for infinite or NaN
/// `x`, so the sum is 0 or NaN).
#[inline(always)]
#[allow(clippy::needless_range_loop)] // derivative index as in the formulas
fn lift_finite<const N: usize>(l: &Lift) -> bool {
    let mut z = 0.0;
    for c in 0..3 {
        z += l.b[c] * 0.0 + l.m[0][c] * 0.0 + l.m[1][c] * 0.0;
        for t in 0..N - 2 {
            z += l.db[t][c] * 0.0 + l.dm[t][0][c] * 0.0 + l.dm[t][1][c] * 0.0;
        }
    }
    z == 0.0
}

impl LiftTile {
    fn boxed() -> Box<Self> {
        let z = [0.0; TILE];
        Box::new(Self { m: [[z; 3]; 2], dm: [[[z; 3]; 2]; 2], b: [z; 3], db: [[z; 3]; 2], valid: z })
    }

    /// Fill from the grid offsets `dx`, `dy` (full-resolution pixels, `TILE` of them).
    #[allow(clippy::needless_range_loop)] // tile arrays are indexed per pixel
    fn fill<const N: usize, const M: u8>(&mut self, pass: &GridPass, dx: &[f32; TILE], dy: &[f32; TILE]) {
        for i in 0..TILE {
            let (x, y) = (dx[i] as f64 * pass.inv_f, dy[i] as f64 * pass.inv_f);
            // Outside the domain (or not finite) the lift is all zeros, so that the per-view
            // rows stay finite and zero weights drop the pixel exactly.
            let l = match lift(super::model_of::<M>(), x, y, pass.k) {
                Some(l) if lift_finite::<N>(&l) => Some(l),
                _ => None,
            };
            let ok = l.is_some();
            let l = l.unwrap_or_default();
            self.valid[i] = f64::from(u8::from(ok));
            for r in 0..2 {
                for c in 0..3 {
                    self.m[r][c][i] = l.m[r][c];
                    for t in 0..N - 2 {
                        self.dm[t][r][c][i] = l.dm[t][r][c];
                    }
                }
            }
            for c in 0..3 {
                self.b[c][i] = l.b[c];
                for t in 0..N - 2 {
                    self.db[t][c][i] = l.db[t][c];
                }
            }
        }
    }
}

#[inline(always)]
fn sel(c: bool, a: f64, b: f64) -> f64 {
    if c { a } else { b }
}

impl ViewTile {
    fn boxed() -> Box<Self> {
        let z = [0.0; TILE];
        Box::new(Self { cost: z, used: z, j: [[z; 4]; 2], wj: [[z; 4]; 2], r: [z; 2], qu: z, ql: z, cu: z, cl: z })
    }
}

/// One view's observations on one tile.
struct ObsTile<'a> {
    ux: &'a [f32; TILE],
    uy: &'a [f32; TILE],
    sl: &'a [f32; TILE],
    cu: &'a [f32; TILE],
    cl: &'a [f32; TILE],
}

impl GridPass {
    /// Cost (and with `JAC` the Gauss–Newton sums) of every view in `views` (all on the
    /// grid of `grid`), each with its up frame.
    pub fn run<const N: usize, const JAC: bool, const CAUCHY: bool>(
        &self,
        grid: &Dense,
        views: &[(&Dense, UpFrame)],
    ) -> Vec<GridSums> {
        let mut sums = vec![GridSums::default(); views.len()];
        let mut lt = LiftTile::boxed();
        let mut vt = ViewTile::boxed();
        let tiles = grid.dx.len() / TILE;
        for t in 0..tiles {
            let range = t * TILE..(t + 1) * TILE;
            let (Some(dx), Some(dy)) = (tile(&grid.dx, &range), tile(&grid.dy, &range)) else { break };
            match self.model {
                FieldModel::Pinhole => lt.fill::<N, 0>(self, dx, dy),
                FieldModel::SimpleRadial => lt.fill::<N, 1>(self, dx, dy),
                FieldModel::Division => lt.fill::<N, 2>(self, dx, dy),
                FieldModel::Ucm => lt.fill::<N, 3>(self, dx, dy),
            }
            for ((d, fr), s) in views.iter().zip(sums.iter_mut()) {
                let (Some(ux), Some(uy), Some(sl), Some(cu), Some(cl)) = (
                    tile(&d.ux, &range),
                    tile(&d.uy, &range),
                    tile(&d.sl, &range),
                    tile(&d.cu, &range),
                    tile(&d.cl, &range),
                ) else {
                    continue;
                };
                let obs = ObsTile { ux, uy, sl, cu, cl };
                let pin = N == 3 && self.model == FieldModel::Pinhole;
                if pin {
                    self.eval::<N, true, JAC, CAUCHY>(&lt, &obs, fr, &mut vt);
                } else {
                    self.eval::<N, false, JAC, CAUCHY>(&lt, &obs, fr, &mut vt);
                }
                reduce::<N, JAC>(&vt, s);
            }
        }
        sums
    }

    /// Branch-free evaluation of pixel `i` of a tile for one view. `PIN`: the pinhole
    /// model, whose lift has constant entries (`M = [I | −m]`, `∂M/∂ℓ = [0 | m]`) that are
    /// not loaded.
    #[inline(always)]
    fn pixel<const N: usize, const PIN: bool, const JAC: bool, const CAUCHY: bool>(
        &self,
        lt: &LiftTile,
        o: &ObsTile<'_>,
        fr: &UpFrame,
        i: usize,
    ) -> PixelOut {
        let i = i % TILE;
        let (ux, uy, uz) = (fr.u.x, fr.u.y, fr.u.z);
        let (iu2, il2, hk, hk2) = (self.iu2, self.il2, self.hk, self.hk2);
        let (use_up, use_lat) = (self.use_up, self.use_lat);
        let cc2 = self.cauchy_c * self.cauchy_c;
        let mut out = PixelOut::default();
        // v = M u (pinhole: M = [I | −m], so v = u_xy + m₂ u_z with m₂ = −m).
        let (m02, m12) = (lt.m[0][2][i], lt.m[1][2][i]);
        let (v0, v1) = if PIN {
            (ux + m02 * uz, uy + m12 * uz)
        } else {
            (lt.m[0][0][i] * ux + lt.m[0][1][i] * uy + m02 * uz, lt.m[1][0][i] * ux + lt.m[1][1][i] * uy + m12 * uz)
        };
        let b = [lt.b[0][i], lt.b[1][i], lt.b[2][i]];
        let sin_lat = b[0] * ux + b[1] * uy + b[2] * uz;
        let nv = (v0 * v0 + v1 * v1).sqrt();
        let ok = lt.valid[i] > 0.0 && nv > MIN_UP_NORM;
        let nv_s = sel(nv > MIN_UP_NORM, nv, 1.0);
        let cu = o.cu[i] as f64;
        let cl = o.cl[i] as f64;
        let (oux, ouy) = (o.ux[i] as f64, o.uy[i] as f64);
        let up_on = use_up && cu > 0.0;
        let lat_on = use_lat && cl > 0.0;
        let r = o.sl[i] as f64 - sin_lat;
        let ql = r * r * il2;
        let (ox, oy, invv, rho_u, psi_u, rho_l, psi_l);
        if CAUCHY {
            // ρ needs a logarithm: computed in a separate loop by the caller.
            invv = 1.0 / nv_s;
            (ox, oy) = (v0 * invv, v1 * invv);
            let (rx, ry) = (oux - ox, ouy - oy);
            let q = (rx * rx + ry * ry) * iu2;
            (rho_u, psi_u) = (q, sel(q.is_finite(), 1.0 / (1.0 + q / cc2), 0.0));
            (rho_l, psi_l) = (ql, sel(ql.is_finite(), 1.0 / (1.0 + ql / cc2), 0.0));
        } else {
            // One division for the three reciprocals 1/|v|, 1/√q_up, 1/√q_lat (the
            // Huber weights need the roots only beyond the threshold).
            let al = r.abs() * self.inv_sl;
            let il = ql <= hk2;
            let al_s = sel(il, 1.0, al);
            // The up residual needs 1/|v| first: |v|·√q_lat in one division, √q_up after.
            let d1 = 1.0 / (nv_s * al_s);
            invv = al_s * d1;
            (ox, oy) = (v0 * invv, v1 * invv);
            let (rx, ry) = (oux - ox, ouy - oy);
            let q = (rx * rx + ry * ry) * iu2;
            let au = q.sqrt();
            let iu = q <= hk2;
            rho_u = sel(iu, q, 2.0 * hk * (au - 0.5 * hk));
            psi_u = sel(iu, 1.0, sel(au.is_finite(), hk / au, 0.0));
            rho_l = sel(il, ql, 2.0 * hk * (al - 0.5 * hk));
            psi_l = sel(il, 1.0, sel(al.is_finite(), hk * (nv_s * d1), 0.0));
        }
        let out_u = sel(use_up, cu * self.out_up, 0.0);
        let out_l = sel(use_lat, cl * self.out_lat, 0.0);
        let uon = ok && up_on;
        let lon = ok && lat_on;
        out.used = sel(ok && (cu > 0.0 || cl > 0.0), 1.0, 0.0);
        let inl_cost = if CAUCHY { 0.0 } else { sel(up_on, cu * rho_u, 0.0) + sel(lat_on, cl * rho_l, 0.0) };
        out.cost = sel(ok, inl_cost, out_u + out_l);
        if CAUCHY {
            out.qu = sel(uon, rho_u, 0.0);
            out.ql = sel(lon, rho_l, 0.0);
            out.cu = sel(uon, cu, 0.0);
            out.cl = sel(lon, cl, 0.0);
        }
        if JAC {
            // ∂û = t tᵀ ∂v / |v| with t = (−û_y, û_x): the up Jacobian is t ⊗ s with
            // s = tᵀ(∂v/∂θ)/|v|, so JᵀJ = s sᵀ and Jᵀr = s (tᵀr), tᵀr = û × U.
            let [b0, b1] = fr.bc;
            let (t0, t1) = (-oy * invv, ox * invv);
            out.e = ox * ouy - oy * oux;
            out.r = r;
            let w = if PIN {
                [t0, t1, t0 * m02 + t1 * m12]
            } else {
                [t0 * lt.m[0][0][i] + t1 * lt.m[1][0][i], t0 * lt.m[0][1][i] + t1 * lt.m[1][1][i], t0 * m02 + t1 * m12]
            };
            for (c, bc) in [b0, b1].iter().enumerate() {
                out.s[c] = w[0] * bc[0] + w[1] * bc[1] + w[2] * bc[2];
                out.jl[c] = b[0] * bc[0] + b[1] * bc[1] + b[2] * bc[2];
            }
            for t in 0..N - 2 {
                let d = &lt.dm[t];
                out.s[2 + t] = if PIN {
                    (t0 * d[0][2][i] + t1 * d[1][2][i]) * uz
                } else {
                    t0 * (d[0][0][i] * ux + d[0][1][i] * uy + d[0][2][i] * uz)
                        + t1 * (d[1][0][i] * ux + d[1][1][i] * uy + d[1][2][i] * uz)
                };
                let db = &lt.db[t];
                out.jl[2 + t] = db[0][i] * ux + db[1][i] * uy + db[2][i] * uz;
            }
            // Invalid pixels have a zero lift (finite rows): zero weights drop them.
            out.au = sel(uon, cu * psi_u * iu2, 0.0);
            out.al = sel(lon, cl * psi_l * il2, 0.0);
        }
        out
    }

    /// One view on one tile: per-pixel values into `vt` (then [`reduce`]).
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // tile arrays are indexed per pixel
    fn eval<const N: usize, const PIN: bool, const JAC: bool, const CAUCHY: bool>(
        &self,
        lt: &LiftTile,
        o: &ObsTile<'_>,
        fr: &UpFrame,
        vt: &mut ViewTile,
    ) {
        for i in 0..TILE {
            let p = self.pixel::<N, PIN, JAC, CAUCHY>(lt, o, fr, i);
            vt.used[i] = p.used;
            vt.cost[i] = p.cost;
            if CAUCHY {
                vt.qu[i] = p.qu;
                vt.ql[i] = p.ql;
                vt.cu[i] = p.cu;
                vt.cl[i] = p.cl;
            }
            if JAC {
                vt.r[0][i] = p.e;
                vt.r[1][i] = p.r;
                for c in 0..N {
                    vt.j[0][c][i] = p.s[c];
                    vt.j[1][c][i] = p.jl[c];
                    vt.wj[0][c][i] = p.au * p.s[c];
                    vt.wj[1][c][i] = p.al * p.jl[c];
                }
            }
        }
        if CAUCHY {
            let cc2 = self.cauchy_c * self.cauchy_c;
            for i in 0..TILE {
                let cost = vt.cu[i] * cc2 * ln_1p(vt.qu[i] / cc2) + vt.cl[i] * cc2 * ln_1p(vt.ql[i] / cc2);
                vt.cost[i] += cost;
            }
        }
    }
}

/// Per-pixel values of one view (see [`GridPass::pixel`]).
#[derive(Debug, Default, Clone, Copy)]
struct PixelOut {
    cost: f64,
    used: f64,
    /// Rows of the up residual across the predicted direction and of the latitude.
    s: [f64; 4],
    jl: [f64; 4],
    /// Their residuals and robust weights.
    e: f64,
    r: f64,
    au: f64,
    al: f64,
    /// Cauchy: squared scaled residuals and confidences (cost computed afterwards).
    qu: f64,
    ql: f64,
    cu: f64,
    cl: f64,
}

/// `TILE` elements of `v` at `range` as a fixed-size array (no bounds checks in the loops).
#[inline(always)]
fn tile<'a>(v: &'a [f32], range: &std::ops::Range<usize>) -> Option<&'a [f32; TILE]> {
    v.get(range.clone())?.try_into().ok()
}

/// Sums of one view's tile into `s`: one pass with two lanes per sum (the accumulators
/// stay in registers and the adds pair up).
#[inline(always)]
#[allow(clippy::needless_range_loop)] // lane and matrix indices, as in the formulas
fn reduce<const N: usize, const JAC: bool>(vt: &ViewTile, s: &mut GridSums) {
    let mut cost = [0.0f64; L];
    let mut used = [0.0f64; L];
    for blk in 0..TILE / L {
        for l in 0..L {
            let i = blk * L + l;
            cost[l] += vt.cost[i];
            used[l] += vt.used[i];
        }
    }
    s.cost += cost.iter().sum::<f64>();
    s.used += used.iter().sum::<f64>() as usize;
    if !JAC {
        return;
    }
    let mut h = [[[0.0f64; L]; 4]; 4];
    let mut g = [[0.0f64; L]; 4];
    for blk in 0..TILE / L {
        for row in 0..2 {
            let (wj, j, r) = (&vt.wj[row], &vt.j[row], &vt.r[row]);
            for a in 0..N {
                for b in a..N {
                    for l in 0..L {
                        let i = blk * L + l;
                        h[a][b][l] += wj[a][i] * j[b][i];
                    }
                }
                for l in 0..L {
                    let i = blk * L + l;
                    g[a][l] += wj[a][i] * r[i];
                }
            }
        }
    }
    for a in 0..N {
        for b in a..N {
            s.h[a][b] += h[a][b].iter().sum::<f64>();
        }
        s.g[a] += g[a].iter().sum::<f64>();
    }
}
