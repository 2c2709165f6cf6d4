//! Structure-of-arrays kernel for the pinhole model with the Huber (or trivial) loss, the
//! default configuration and the hot path of every LM iteration.
//!
//! Pixels are processed in chunks: a branch-free pass over plain `f64` arrays evaluates the
//! field, its Jacobian and the robust weights (the compiler vectorises it: square roots and
//! divisions two pixels at a time), and a second pass accumulates cost, `JᵀJ` and `Jᵀr` in
//! exactly the order of the scalar kernel, so the sums are bit-identical to it (terms of
//! skipped residuals enter as exact zeros; the Cauchy cost uses a branch-free `ln_1p` within
//! a few ulp of libm's so that the loop still vectorises).
use crate::fields::Px;
use crate::model::UpFrame;

/// Pixels per chunk (the chunk buffers stay in L1).
const CH: usize = 64;

/// Same threshold as `model::MIN_UP_NORM`: the up direction is undefined below it.
const MIN_UP_NORM: f64 = 1e-6;

/// Constants of one view's pass.
pub(super) struct PinholePass {
    pub inv_f: f64,
    pub iu2: f64,
    pub il2: f64,
    /// Huber threshold (∞ for the trivial loss) and its square.
    pub hk: f64,
    pub hk2: f64,
    /// Cauchy scale `c` (used with `CAUCHY`).
    pub cauchy_c: f64,
    /// Cost of an up / latitude residual of a pixel outside the domain.
    pub out_up: f64,
    pub out_lat: f64,
    pub use_up: bool,
    pub use_lat: bool,
}

/// Accumulated sums (upper triangle of `h` only).
#[derive(Default)]
pub(super) struct Sums {
    pub cost: f64,
    pub used: usize,
    pub h: [[f64; 4]; 4],
    pub g: [f64; 4],
}

#[derive(Clone, Copy)]
struct Chunk {
    x: [f64; CH],
    y: [f64; CH],
    pux: [f64; CH],
    puy: [f64; CH],
    psl: [f64; CH],
    cu: [f64; CH],
    cl: [f64; CH],
    // outputs
    valid: [f64; CH],
    cost_u: [f64; CH],
    cost_l: [f64; CH],
    au: [f64; CH],
    rx: [f64; CH],
    ry: [f64; CH],
    j0: [[f64; CH]; 3],
    j1: [[f64; CH]; 3],
    al: [f64; CH],
    rl: [f64; CH],
    jl: [[f64; CH]; 3],
}

impl Chunk {
    fn new() -> Self {
        let z = [0.0; CH];
        Self {
            x: z,
            y: z,
            pux: z,
            puy: z,
            psl: z,
            cu: z,
            cl: z,
            valid: z,
            cost_u: z,
            cost_l: z,
            au: z,
            rx: z,
            ry: z,
            j0: [z; 3],
            j1: [z; 3],
            al: z,
            rl: z,
            jl: [z; 3],
        }
    }
}

#[inline(always)]
fn sel(c: bool, a: f64, b: f64) -> f64 {
    if c { a } else { b }
}

impl PinholePass {
    /// Cost (and with `JAC` the Gauss–Newton sums) of the pixels `px` for up direction `fr`.
    /// `CAUCHY`: the Cauchy loss with scale `cauchy_c` instead of Huber.
    pub fn run<const JAC: bool, const CAUCHY: bool>(&self, px: &[Px], fr: &UpFrame) -> Sums {
        let mut s = Sums::default();
        let mut ch = Box::new(Chunk::new());
        for part in px.chunks(CH) {
            let n = part.len();
            for (i, p) in part.iter().enumerate() {
                ch.x[i] = p.dx as f64 * self.inv_f;
                ch.y[i] = p.dy as f64 * self.inv_f;
                ch.pux[i] = p.up[0] as f64;
                ch.puy[i] = p.up[1] as f64;
                ch.psl[i] = p.sin_lat as f64;
                ch.cu[i] = p.c_up as f64;
                ch.cl[i] = p.c_lat as f64;
            }
            self.eval::<JAC, CAUCHY>(&mut ch, n, fr);
            self.accumulate::<JAC>(&ch, n, &mut s);
        }
        s
    }

    /// Branch-free evaluation of the chunk's first `n` pixels (formulas of
    /// `model::eval_pixel` for the pinhole model, term by term).
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // the chunk arrays are indexed per pixel
    fn eval<const JAC: bool, const CAUCHY: bool>(&self, ch: &mut Chunk, n: usize, fr: &UpFrame) {
        let n = n.min(CH);
        let (ux, uy, uz) = (fr.u.x, fr.u.y, fr.u.z);
        let [b0, b1] = fr.bc;
        let (iu2, il2, hk, hk2) = (self.iu2, self.il2, self.hk, self.hk2);
        let (use_up, use_lat) = (self.use_up, self.use_lat);
        for i in 0..n {
            let (x, y) = (ch.x[i], ch.y[i]);
            let r2 = x * x + y * y;
            let wx = ux - uz * x;
            let wy = uy - uz * y;
            // D = I: v = (wx + 0·wy, 0·wx + wy) as in the generic kernel.
            let v0 = wx + 0.0 * wy;
            let v1 = 0.0 * wx + wy;
            let nx = (r2 + 1.0).sqrt();
            let inv = 1.0 / nx;
            let b = [x * inv, y * inv, inv];
            let sin_lat = b[0] * ux + b[1] * uy + b[2] * uz;
            let nv = (v0 * v0 + v1 * v1).sqrt();
            // `!(nv > MIN)` is the generic kernel's `nv.is_nan() || nv <= MIN`.
            let ok = nv > MIN_UP_NORM;
            let invv = 1.0 / nv;
            let (ox, oy) = (v0 * invv, v1 * invv);
            let cu = ch.cu[i];
            let cl = ch.cl[i];
            let up_on = use_up && cu > 0.0;
            let lat_on = use_lat && cl > 0.0;
            // Up residual and Huber terms.
            let rx = ch.pux[i] - ox;
            let ry = ch.puy[i] - oy;
            let q = (rx * rx + ry * ry) * iu2;
            let (rho_u, psi_u) = self.rho_psi::<CAUCHY>(q, hk, hk2);
            // Latitude residual.
            let r = ch.psl[i] - sin_lat;
            let ql = r * r * il2;
            let (rho_l, psi_l) = self.rho_psi::<CAUCHY>(ql, hk, hk2);
            let out_u = sel(use_up, cu * self.out_up, 0.0);
            let out_l = sel(use_lat, cl * self.out_lat, 0.0);
            ch.valid[i] = sel(ok, 1.0, 0.0);
            ch.cost_u[i] = sel(ok, sel(up_on, cu * rho_u, 0.0), out_u);
            ch.cost_l[i] = sel(ok, sel(lat_on, cl * rho_l, 0.0), out_l);
            if JAC {
                let uon = ok && up_on;
                let lon = ok && lat_on;
                ch.au[i] = sel(uon, cu * psi_u * iu2, 0.0);
                ch.rx[i] = sel(uon, rx, 0.0);
                ch.ry[i] = sel(uon, ry, 0.0);
                ch.al[i] = sel(lon, cl * psi_l * il2, 0.0);
                ch.rl[i] = sel(lon, r, 0.0);
                // dv/du = [I | −m] times the basis columns; dv/dℓ = uz·m.
                let a0 = [1.0, 0.0, -(x + 0.0 * y)];
                let a1 = [0.0, 1.0, -(0.0 * x + y)];
                let mut dv0 = [0.0; 3];
                let mut dv1 = [0.0; 3];
                let mut jl = [0.0; 3];
                for (c, bc) in [b0, b1].iter().enumerate() {
                    dv0[c] = a0[0] * bc[0] + a0[1] * bc[1] + a0[2] * bc[2];
                    dv1[c] = a1[0] * bc[0] + a1[1] * bc[1] + a1[2] * bc[2];
                    jl[c] = b[0] * bc[0] + b[1] * bc[1] + b[2] * bc[2];
                }
                // dm/dℓ = −m; dD = 0 for k = 0.
                let (dmx, dmy) = (-x, -y);
                dv0[2] = 0.0 * wx + 0.0 * wy - uz * (dmx + 0.0 * dmy);
                dv1[2] = 0.0 * wx + 0.0 * wy - uz * (0.0 * dmx + dmy);
                jl[2] = ((ux - sin_lat * b[0]) * dmx + (uy - sin_lat * b[1]) * dmy) * inv;
                let n00 = (1.0 - ox * ox) * invv;
                let n01 = -ox * oy * invv;
                let n11 = (1.0 - oy * oy) * invv;
                for c in 0..3 {
                    ch.j0[c][i] = sel(uon, n00 * dv0[c] + n01 * dv1[c], 0.0);
                    ch.j1[c][i] = sel(uon, n01 * dv0[c] + n11 * dv1[c], 0.0);
                    ch.jl[c][i] = sel(lon, jl[c], 0.0);
                }
            }
        }
    }

    /// 2ρ and ψ = ρ'/r of a scaled residual whose square is `q` (as `RobustLoss::rho` and
    /// `weight` of `√q`; Huber inliers need no square root).
    #[inline(always)]
    fn rho_psi<const CAUCHY: bool>(&self, q: f64, hk: f64, hk2: f64) -> (f64, f64) {
        if CAUCHY {
            let c = self.cauchy_c;
            let x = q / (c * c);
            (2.0 * (0.5 * c * c * super::vmath::ln_1p(x)), sel(q.is_finite(), 1.0 / (1.0 + x), 0.0))
        } else {
            let a = q.sqrt();
            let inl = q <= hk2;
            (sel(inl, q, 2.0 * hk * (a - 0.5 * hk)), sel(inl, 1.0, sel(a.is_finite(), hk / a, 0.0)))
        }
    }

    /// Sums in pixel order, as the scalar kernel adds them.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // index loops mirror the scalar kernel's sums
    fn accumulate<const JAC: bool>(&self, ch: &Chunk, n: usize, s: &mut Sums) {
        let n = n.min(CH);
        for i in 0..n {
            s.cost += ch.cost_u[i];
            s.cost += ch.cost_l[i];
            s.used += usize::from(ch.valid[i] != 0.0);
            if JAC {
                let a = ch.au[i];
                let j0 = [ch.j0[0][i], ch.j0[1][i], ch.j0[2][i]];
                let j1 = [ch.j1[0][i], ch.j1[1][i], ch.j1[2][i]];
                let jl = [ch.jl[0][i], ch.jl[1][i], ch.jl[2][i]];
                let (rx, ry, al, rl) = (ch.rx[i], ch.ry[i], ch.al[i], ch.rl[i]);
                let mut score = [0.0f64; 3];
                for r in 0..3 {
                    let (a0, a1) = (a * j0[r], a * j1[r]);
                    for c in r..3 {
                        s.h[r][c] += a0 * j0[c];
                        s.h[r][c] += a1 * j1[c];
                    }
                    score[r] += a * (j0[r] * rx + j1[r] * ry);
                }
                for r in 0..3 {
                    let ar = al * jl[r];
                    for c in r..3 {
                        s.h[r][c] += ar * jl[c];
                    }
                    score[r] += al * jl[r] * rl;
                }
                for r in 0..3 {
                    s.g[r] += score[r];
                }
            }
        }
    }
}
