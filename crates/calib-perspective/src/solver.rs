//! Levenberg–Marquardt over (per-view up direction, shared log f and k) with a Schur
//! complement over the per-view gravity blocks (spec §4.3–4.7).
use nalgebra::{DMatrix, Matrix2, Vector2, Vector3};

use calib_core::robust::RobustLoss;

use crate::fields::{self, View};
use crate::model::{FieldModel, UpFrame, eval_pixel};
use crate::sphere::{sphere_plus, tangent_basis};

mod grid_kernel;
mod pinhole_kernel;
mod vmath;

pub(crate) use grid_kernel::TILE;

/// Solver settings derived from the public config.
#[derive(Debug, Clone)]
pub(crate) struct Settings {
    pub model: FieldModel,
    pub sigma_up: f64,
    pub sigma_lat: f64,
    pub loss: RobustLoss,
    pub use_up: bool,
    pub use_lat: bool,
    /// Gaussian prior on (ℓ, k): mean and information matrix (zero rows for absent parts).
    pub intrinsics_prior: Option<([f64; 2], [[f64; 2]; 2])>,
    pub l_range: (f64, f64),
    pub k_range: (f64, f64),
    pub cost_tolerance: f64,
    pub step_tolerance: f64,
    pub lambda0: f64,
}

/// Estimated state.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct State {
    pub ups: Vec<Vector3<f64>>,
    pub l: f64,
    pub k: f64,
}

/// Linearisation of one view: Gauss–Newton blocks in (δ1, δ2, ℓ, k).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct ViewLin {
    pub cost: f64,
    pub h: [[f64; 4]; 4],
    pub g: [f64; 4],
    /// Σ sᵢsᵢᵀ of the per-pixel scores (sandwich "meat"), only when requested.
    pub meat: [[f64; 4]; 4],
    /// Robust-loss Hessian (sandwich "bread", uses ρ''), only when requested.
    pub bread: [[f64; 4]; 4],
    pub used: usize,
}

/// Why the LM stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Termination {
    /// Relative cost decrease below the tolerance.
    CostConverged,
    /// Step norm below the tolerance.
    StepConverged,
    /// No step decreased the cost even with the largest damping.
    DampingSaturated,
    /// Iteration limit reached.
    MaxIterations,
}

/// Model of a const-generic tag (lets the compiler drop the other models' branches).
#[inline(always)]
const fn model_of<const M: u8>() -> FieldModel {
    match M {
        0 => FieldModel::Pinhole,
        1 => FieldModel::SimpleRadial,
        2 => FieldModel::Division,
        _ => FieldModel::Ucm,
    }
}

/// Second derivative of the robust loss (calib-core's `RobustLoss` has `rho` and `weight`
/// only; candidate to move there).
#[inline]
pub(crate) fn rho2(loss: &RobustLoss, r: f64) -> f64 {
    let a = r.abs();
    match *loss {
        RobustLoss::Trivial => 1.0,
        RobustLoss::Huber { k } => f64::from(u8::from(a <= k)),
        RobustLoss::Cauchy { c } => {
            let q = (r / c).powi(2);
            (1.0 - q) / ((1.0 + q) * (1.0 + q))
        }
        RobustLoss::Tukey { c } => {
            if a <= c {
                let q = (r / c).powi(2);
                (1.0 - q) * (1.0 - 5.0 * q)
            } else {
                0.0
            }
        }
    }
}

#[inline]
fn add_outer<const N: usize>(h: &mut [[f64; 4]; 4], a: f64, j: &[f64; 4]) {
    for r in 0..N {
        let ar = a * j[r];
        for c in r..N {
            h[r][c] += ar * j[c];
        }
    }
}

/// Below this many pixels in total a linearisation runs on one thread.
const PARALLEL_MIN_PIXELS: usize = 40_000;

impl Settings {
    pub fn p(&self) -> usize {
        self.model.num_intrinsics()
    }

    /// Linearise (or, with `jac = false`, only cost) one view.
    pub fn lin_view(&self, v: &View, u: &Vector3<f64>, l: f64, k: f64, jac: bool, meat: bool) -> ViewLin {
        if !meat {
            // Hot path of every LM iteration: specialised on model, loss and Jacobian mode.
            let huber = matches!(self.loss, RobustLoss::Huber { .. } | RobustLoss::Trivial);
            let cauchy = matches!(self.loss, RobustLoss::Cauchy { .. });
            return match (self.model, huber, jac) {
                (FieldModel::Pinhole, true, true) => self.lin_pinhole::<true, false>(v, u, l),
                (FieldModel::Pinhole, true, false) => self.lin_pinhole::<false, false>(v, u, l),
                (FieldModel::Pinhole, false, true) if cauchy => self.lin_pinhole::<true, true>(v, u, l),
                (FieldModel::Pinhole, false, false) if cauchy => self.lin_pinhole::<false, true>(v, u, l),
                (FieldModel::Pinhole, false, true) => self.lin_fast::<3, 0, false, true>(v, u, l, k),
                (FieldModel::Pinhole, false, false) => self.lin_fast::<3, 0, false, false>(v, u, l, k),
                (FieldModel::SimpleRadial, true, true) => self.lin_fast::<4, 1, true, true>(v, u, l, k),
                (FieldModel::SimpleRadial, true, false) => self.lin_fast::<4, 1, true, false>(v, u, l, k),
                (FieldModel::SimpleRadial, false, true) => self.lin_fast::<4, 1, false, true>(v, u, l, k),
                (FieldModel::SimpleRadial, false, false) => self.lin_fast::<4, 1, false, false>(v, u, l, k),
                (FieldModel::Division, true, true) => self.lin_fast::<4, 2, true, true>(v, u, l, k),
                (FieldModel::Division, true, false) => self.lin_fast::<4, 2, true, false>(v, u, l, k),
                (FieldModel::Division, false, true) => self.lin_fast::<4, 2, false, true>(v, u, l, k),
                (FieldModel::Division, false, false) => self.lin_fast::<4, 2, false, false>(v, u, l, k),
                (FieldModel::Ucm, true, true) => self.lin_fast::<4, 3, true, true>(v, u, l, k),
                (FieldModel::Ucm, true, false) => self.lin_fast::<4, 3, true, false>(v, u, l, k),
                (FieldModel::Ucm, false, true) => self.lin_fast::<4, 3, false, true>(v, u, l, k),
                (FieldModel::Ucm, false, false) => self.lin_fast::<4, 3, false, false>(v, u, l, k),
            };
        }
        match self.model {
            FieldModel::Pinhole => self.lin_view_n::<3, 0>(v, u, l, k, jac, meat),
            FieldModel::SimpleRadial => self.lin_view_n::<4, 1>(v, u, l, k, jac, meat),
            FieldModel::Division => self.lin_view_n::<4, 2>(v, u, l, k, jac, meat),
            FieldModel::Ucm => self.lin_view_n::<4, 3>(v, u, l, k, jac, meat),
        }
    }

    /// Pinhole with the Huber, trivial or (`CAUCHY`) Cauchy loss: the structure-of-arrays
    /// kernel.
    fn lin_pinhole<const JAC: bool, const CAUCHY: bool>(&self, v: &View, u: &Vector3<f64>, l: f64) -> ViewLin {
        let b = tangent_basis(u);
        let fr = UpFrame::new(*u, &b);
        let hk = match self.loss {
            RobustLoss::Huber { k } => k,
            _ => f64::INFINITY,
        };
        let pass = pinhole_kernel::PinholePass {
            inv_f: (-l).exp(),
            iu2: 1.0 / (self.sigma_up * self.sigma_up),
            il2: 1.0 / (self.sigma_lat * self.sigma_lat),
            hk,
            hk2: hk * hk,
            cauchy_c: match self.loss {
                RobustLoss::Cauchy { c } => c,
                _ => 1.0,
            },
            out_up: 2.0 * self.loss.rho(2.0 / self.sigma_up),
            out_lat: 2.0 * self.loss.rho(2.0 / self.sigma_lat),
            use_up: self.use_up,
            use_lat: self.use_lat,
        };
        let s = pass.run::<JAC, CAUCHY>(&v.px, &fr);
        let mut out = ViewLin { cost: s.cost, h: s.h, g: s.g, used: s.used, ..ViewLin::default() };
        self.add_up_prior::<3>(v, u, &b, JAC, false, &mut out);
        out
    }

    /// The per-pixel kernel without the sandwich matrices: `HUBER` selects the inlined Huber
    /// (or trivial) loss evaluated on squared residuals (no square root for inliers), `JAC`
    /// the Jacobian accumulation. Same sums in the same order as [`Self::lin_view_n`]; the
    /// only difference is rounding in ρ (`q` instead of `(√q)²`), about 1e-16 relative.
    fn lin_fast<const N: usize, const M: u8, const HUBER: bool, const JAC: bool>(
        &self,
        v: &View,
        u: &Vector3<f64>,
        l: f64,
        k: f64,
    ) -> ViewLin {
        let b = tangent_basis(u);
        let fr = UpFrame::new(*u, &b);
        let inv_f = (-l).exp();
        let (iu2, il2) = (1.0 / (self.sigma_up * self.sigma_up), 1.0 / (self.sigma_lat * self.sigma_lat));
        let loss = self.loss;
        let hk = match loss {
            RobustLoss::Huber { k } => k,
            _ => f64::INFINITY,
        };
        let hk2 = hk * hk;
        // 2ρ and ψ = ρ'/r of a scaled residual whose square is `q` (`a`: its modulus, for
        // the generic loss).
        let rho_psi = |q: f64, a: f64| -> (f64, f64) {
            if HUBER {
                if q <= hk2 {
                    (q, 1.0)
                } else {
                    let a = q.sqrt();
                    (2.0 * hk * (a - 0.5 * hk), if a.is_finite() { hk / a } else { 0.0 })
                }
            } else {
                (2.0 * loss.rho(a), loss.weight(a))
            }
        };
        let out_up = 2.0 * loss.rho(2.0 / self.sigma_up);
        let out_lat = 2.0 * loss.rho(2.0 / self.sigma_lat);
        let (use_up, use_lat) = (self.use_up, self.use_lat);
        let inv_sl = 1.0 / self.sigma_lat;
        let mut cost = 0.0f64;
        let mut used = 0usize;
        let mut h = [[0.0f64; 4]; 4];
        let mut g = [0.0f64; 4];
        for p in &v.px {
            let x = p.dx as f64 * inv_f;
            let y = p.dy as f64 * inv_f;
            let Some(e) = eval_pixel(model_of::<M>(), x, y, k, &fr, JAC) else {
                if use_up {
                    cost += p.c_up as f64 * out_up;
                }
                if use_lat {
                    cost += p.c_lat as f64 * out_lat;
                }
                continue;
            };
            used += 1;
            let mut score = [0.0f64; 4];
            if use_up && p.c_up > 0.0 {
                let rx = p.up[0] as f64 - e.up[0];
                let ry = p.up[1] as f64 - e.up[1];
                let q = (rx * rx + ry * ry) * iu2;
                let (rho, psi) = rho_psi(q, if HUBER { 0.0 } else { q.sqrt() });
                let c = p.c_up as f64;
                cost += c * rho;
                if JAC {
                    let a = c * psi * iu2;
                    let (j0, j1) = (&e.j_up[0], &e.j_up[1]);
                    for r in 0..N {
                        let (a0, a1) = (a * j0[r], a * j1[r]);
                        for cc in r..N {
                            h[r][cc] += a0 * j0[cc];
                            h[r][cc] += a1 * j1[cc];
                        }
                        score[r] += a * (j0[r] * rx + j1[r] * ry);
                    }
                }
            }
            if use_lat && p.c_lat > 0.0 {
                let r = p.sin_lat as f64 - e.sin_lat;
                let (rho, psi) = rho_psi(r * r * il2, if HUBER { 0.0 } else { r.abs() * inv_sl });
                let c = p.c_lat as f64;
                cost += c * rho;
                if JAC {
                    let a = c * psi * il2;
                    let jl = &e.j_lat;
                    for rr in 0..N {
                        let ar = a * jl[rr];
                        for cc in rr..N {
                            h[rr][cc] += ar * jl[cc];
                        }
                        score[rr] += a * jl[rr] * r;
                    }
                }
            }
            if JAC {
                for i in 0..N {
                    g[i] += score[i];
                }
            }
        }
        let mut out = ViewLin { cost, h, g, used, ..ViewLin::default() };
        self.add_up_prior::<N>(v, u, &b, JAC, false, &mut out);
        out
    }

    /// Gravity prior of a view and symmetrisation of the accumulated upper triangles.
    fn add_up_prior<const N: usize>(
        &self,
        v: &View,
        u: &Vector3<f64>,
        b: &nalgebra::Matrix3x2<f64>,
        jac: bool,
        meat: bool,
        out: &mut ViewLin,
    ) {
        if let Some((up0, info)) = v.up_prior {
            // Residual Bᵀ(u0 − u) with unit Jacobian in the tangent chart.
            let r = b.transpose() * (up0 - u);
            // Far from the prior (> 90°) the tangent residual shrinks; use the chord instead.
            let chord = (up0 - u).norm_squared();
            out.cost += info * chord.max(r.norm_squared());
            if jac {
                for i in 0..2 {
                    out.h[i][i] += info;
                    out.g[i] += info * r[i];
                    if meat {
                        out.meat[i][i] += info;
                        out.bread[i][i] += info;
                    }
                }
            }
        }
        for r in 0..N {
            for c in 0..r {
                out.h[r][c] = out.h[c][r];
                out.meat[r][c] = out.meat[c][r];
                out.bread[r][c] = out.bread[c][r];
            }
        }
    }

    fn lin_view_n<const N: usize, const M: u8>(
        &self,
        v: &View,
        u: &Vector3<f64>,
        l: f64,
        k: f64,
        jac: bool,
        meat: bool,
    ) -> ViewLin {
        let b = tangent_basis(u);
        let fr = UpFrame::new(*u, &b);
        let inv_f = (-l).exp();
        let (iu2, il2) = (1.0 / (self.sigma_up * self.sigma_up), 1.0 / (self.sigma_lat * self.sigma_lat));
        let loss = self.loss;
        // A pixel outside the model's domain costs as much as the worst residual, so that
        // moving the intrinsics cannot lower the cost by masking pixels.
        let out_up = 2.0 * loss.rho(2.0 / self.sigma_up);
        let out_lat = 2.0 * loss.rho(2.0 / self.sigma_lat);
        let mut out = ViewLin::default();
        for p in &v.px {
            let x = p.dx as f64 * inv_f;
            let y = p.dy as f64 * inv_f;
            let Some(e) = eval_pixel(model_of::<M>(), x, y, k, &fr, jac) else {
                if self.use_up {
                    out.cost += p.c_up as f64 * out_up;
                }
                if self.use_lat {
                    out.cost += p.c_lat as f64 * out_lat;
                }
                continue;
            };
            out.used += 1;
            let mut score = [0.0f64; 4];
            if self.use_up && p.c_up > 0.0 {
                let rx = p.up[0] as f64 - e.up[0];
                let ry = p.up[1] as f64 - e.up[1];
                let rw = ((rx * rx + ry * ry) * iu2).sqrt();
                let (rho, psi) = (2.0 * loss.rho(rw), loss.weight(rw));
                let c = p.c_up as f64;
                out.cost += c * rho;
                if jac {
                    let a = c * psi * iu2;
                    add_outer::<N>(&mut out.h, a, &e.j_up[0]);
                    add_outer::<N>(&mut out.h, a, &e.j_up[1]);
                    if meat {
                        // Bread: ρ'' along the residual direction, ρ'/r across it.
                        add_outer::<N>(&mut out.bread, a, &e.j_up[0]);
                        add_outer::<N>(&mut out.bread, a, &e.j_up[1]);
                        let n = (rx * rx + ry * ry).sqrt().max(1e-300);
                        let mut jr = [0.0; 4];
                        for (i, v) in jr.iter_mut().enumerate().take(N) {
                            *v = (e.j_up[0][i] * rx + e.j_up[1][i] * ry) / n;
                        }
                        add_outer::<N>(&mut out.bread, c * iu2 * (rho2(&loss, rw) - psi), &jr);
                    }
                    for (i, s) in score.iter_mut().enumerate().take(N) {
                        *s += a * (e.j_up[0][i] * rx + e.j_up[1][i] * ry);
                    }
                }
            }
            if self.use_lat && p.c_lat > 0.0 {
                let r = p.sin_lat as f64 - e.sin_lat;
                let rw = r.abs() / self.sigma_lat;
                let (rho, psi) = (2.0 * loss.rho(rw), loss.weight(rw));
                let c = p.c_lat as f64;
                out.cost += c * rho;
                if jac {
                    let a = c * psi * il2;
                    add_outer::<N>(&mut out.h, a, &e.j_lat);
                    if meat {
                        add_outer::<N>(&mut out.bread, c * il2 * rho2(&loss, rw), &e.j_lat);
                    }
                    for (i, s) in score.iter_mut().enumerate().take(N) {
                        *s += a * e.j_lat[i] * r;
                    }
                }
            }
            if jac {
                for (i, s) in score.iter().enumerate().take(N) {
                    out.g[i] += s;
                }
                if meat {
                    add_outer::<N>(&mut out.meat, 1.0, &score);
                }
            }
        }
        self.add_up_prior::<N>(v, u, &b, jac, meat, &mut out);
        out
    }

    /// Intrinsics prior: (cost, H_cc addition, g_c addition).
    fn intrinsics_prior(&self, l: f64, k: f64) -> (f64, [[f64; 2]; 2], [f64; 2]) {
        let Some((m, info)) = self.intrinsics_prior else {
            return (0.0, [[0.0; 2]; 2], [0.0; 2]);
        };
        let p = self.p();
        let d = [m[0] - l, if p == 2 { m[1] - k } else { 0.0 }];
        let mut h = [[0.0; 2]; 2];
        let mut g = [0.0; 2];
        let mut cost = 0.0;
        for a in 0..p {
            for b in 0..p {
                h[a][b] = info[a][b];
                g[a] += info[a][b] * d[b];
                cost += d[a] * info[a][b] * d[b];
            }
        }
        (cost, h, g)
    }

    pub fn cost(&self, views: &[View], s: &State) -> f64 {
        let data: f64 = self.lin_views(views, s, false, false).iter().map(|l| l.cost).sum();
        data + self.intrinsics_prior(s.l, s.k).0
    }

    /// Linearise every view, on up to `available_parallelism()` threads when there is enough
    /// work (views are independent given the state; results are in view order, so the sums
    /// are bit-identical to a serial run).
    fn lin_views(&self, views: &[View], s: &State, jac: bool, meat: bool) -> Vec<ViewLin> {
        let pixels: usize = views.iter().map(|v| v.px.len()).sum();
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).min(views.len());
        // The shared lift pays off from two views on; one view runs the per-view kernels.
        if !meat && views.len() >= 2 && self.grid_pass(s).is_some() && views.iter().all(|v| v.dense.is_some()) {
            if threads <= 1 || pixels < PARALLEL_MIN_PIXELS {
                return self.lin_views_grid(views, &s.ups, s, jac);
            }
            let chunk = views.len().div_ceil(threads);
            return std::thread::scope(|sc| {
                let handles: Vec<_> = views
                    .chunks(chunk)
                    .zip(s.ups.chunks(chunk))
                    .map(|(vs, us)| sc.spawn(move || self.lin_views_grid(vs, us, s, jac)))
                    .collect();
                let mut out = Vec::with_capacity(views.len());
                for (h, (vs, us)) in handles.into_iter().zip(views.chunks(chunk).zip(s.ups.chunks(chunk))) {
                    match h.join() {
                        Ok(v) => out.extend(v),
                        Err(_) => out.extend(self.lin_views_grid(vs, us, s, jac)),
                    }
                }
                out
            });
        }
        if threads <= 1 || pixels < PARALLEL_MIN_PIXELS {
            return views.iter().zip(&s.ups).map(|(v, u)| self.lin_view(v, u, s.l, s.k, jac, meat)).collect();
        }
        let chunk = views.len().div_ceil(threads);
        std::thread::scope(|sc| {
            let handles: Vec<_> = views
                .chunks(chunk)
                .zip(s.ups.chunks(chunk))
                .map(|(vs, us)| {
                    sc.spawn(move || {
                        vs.iter().zip(us).map(|(v, u)| self.lin_view(v, u, s.l, s.k, jac, meat)).collect::<Vec<_>>()
                    })
                })
                .collect();
            let mut out = Vec::with_capacity(views.len());
            for (h, (vs, us)) in handles.into_iter().zip(views.chunks(chunk).zip(s.ups.chunks(chunk))) {
                // A panicking worker cannot happen short of a bug; fall back to a serial run.
                match h.join() {
                    Ok(v) => out.extend(v),
                    Err(_) => out.extend(vs.iter().zip(us).map(|(v, u)| self.lin_view(v, u, s.l, s.k, jac, meat))),
                }
            }
            out
        })
    }

    /// The shared-grid pass for the current loss, if it has one (Huber, trivial, Cauchy).
    fn grid_pass(&self, s: &State) -> Option<(grid_kernel::GridPass, bool)> {
        let (hk, cauchy_c, cauchy) = match self.loss {
            RobustLoss::Huber { k } => (k, 1.0, false),
            RobustLoss::Trivial => (f64::INFINITY, 1.0, false),
            RobustLoss::Cauchy { c } => (f64::INFINITY, c, true),
            RobustLoss::Tukey { .. } => return None,
        };
        let pass = grid_kernel::GridPass {
            model: self.model,
            inv_f: (-s.l).exp(),
            k: if self.model == FieldModel::Pinhole { 0.0 } else { s.k },
            iu2: 1.0 / (self.sigma_up * self.sigma_up),
            il2: 1.0 / (self.sigma_lat * self.sigma_lat),
            inv_sl: 1.0 / self.sigma_lat,
            hk,
            hk2: hk * hk,
            cauchy_c,
            out_up: 2.0 * self.loss.rho(2.0 / self.sigma_up),
            out_lat: 2.0 * self.loss.rho(2.0 / self.sigma_lat),
            use_up: self.use_up,
            use_lat: self.use_lat,
        };
        Some((pass, cauchy))
    }

    /// Linearise views (each with `dense` data) with the shared-grid kernel: views with the
    /// same grid share one lift per tile.
    fn lin_views_grid(&self, views: &[View], ups: &[Vector3<f64>], s: &State, jac: bool) -> Vec<ViewLin> {
        let Some((pass, cauchy)) = self.grid_pass(s) else {
            return views.iter().zip(ups).map(|(v, u)| self.lin_view(v, u, s.l, s.k, jac, false)).collect();
        };
        let n = views.len();
        let mut out: Vec<Option<ViewLin>> = vec![None; n];
        for i in 0..n {
            let Some(grid) = views[i].dense.as_ref() else { continue };
            if out[i].is_some() {
                continue;
            }
            let idx: Vec<usize> = (i..n)
                .filter(|&j| out[j].is_none() && views[j].dense.as_ref().is_some_and(|d| d.key == grid.key))
                .collect();
            let frames: Vec<(&fields::Dense, UpFrame, nalgebra::Matrix3x2<f64>)> = idx
                .iter()
                .filter_map(|&j| {
                    let b = tangent_basis(&ups[j]);
                    Some((views[j].dense.as_ref()?, UpFrame::new(ups[j], &b), b))
                })
                .collect();
            let fr: Vec<(&fields::Dense, UpFrame)> = frames.iter().map(|(d, f, _)| (*d, *f)).collect();
            let sums = match (self.model == FieldModel::Pinhole, jac, cauchy) {
                (true, true, false) => pass.run::<3, true, false>(grid, &fr),
                (true, false, false) => pass.run::<3, false, false>(grid, &fr),
                (true, true, true) => pass.run::<3, true, true>(grid, &fr),
                (true, false, true) => pass.run::<3, false, true>(grid, &fr),
                (false, true, false) => pass.run::<4, true, false>(grid, &fr),
                (false, false, false) => pass.run::<4, false, false>(grid, &fr),
                (false, true, true) => pass.run::<4, true, true>(grid, &fr),
                (false, false, true) => pass.run::<4, false, true>(grid, &fr),
            };
            for ((&j, sm), (_, _, b)) in idx.iter().zip(sums).zip(&frames) {
                let mut lin = ViewLin { cost: sm.cost, h: sm.h, g: sm.g, used: sm.used, ..ViewLin::default() };
                self.add_up_prior::<4>(&views[j], &ups[j], b, jac, false, &mut lin);
                out[j] = Some(lin);
            }
        }
        out.into_iter()
            .zip(views.iter().zip(ups))
            .map(|(o, (v, u))| o.unwrap_or_else(|| self.lin_view(v, u, s.l, s.k, jac, false)))
            .collect()
    }

    pub fn build(&self, views: &[View], s: &State, meat: bool) -> (f64, Vec<ViewLin>) {
        let lins = self.lin_views(views, s, true, meat);
        let cost = lins.iter().map(|l| l.cost).sum::<f64>() + self.intrinsics_prior(s.l, s.k).0;
        (cost, lins)
    }

    /// Damped Schur-complement step. `fixed_intrinsics`: gravity only. `None` if singular.
    pub fn step(
        &self,
        lins: &[ViewLin],
        s: &State,
        lam: f64,
        fixed_intrinsics: bool,
    ) -> Option<(Vec<Vector2<f64>>, [f64; 2])> {
        let p = self.p();
        let damp = |d: f64| d + (lam * d).max(1e-9);
        let (_, hp, gp) = self.intrinsics_prior(s.l, s.k);
        let mut sm = DMatrix::<f64>::zeros(p, p);
        let mut sv = nalgebra::DVector::<f64>::zeros(p);
        for a in 0..p {
            for b in 0..p {
                sm[(a, b)] = lins.iter().map(|l| l.h[2 + a][2 + b]).sum::<f64>() + hp[a][b];
            }
            sv[a] = lins.iter().map(|l| l.g[2 + a]).sum::<f64>() + gp[a];
        }
        for a in 0..p {
            sm[(a, a)] = damp(sm[(a, a)]);
        }
        let mut cache = Vec::with_capacity(lins.len());
        for l in lins {
            let hgg = Matrix2::new(damp(l.h[0][0]), l.h[0][1], l.h[1][0], damp(l.h[1][1]));
            let gi = hgg.try_inverse()?;
            let bg = Vector2::new(l.g[0], l.g[1]);
            let hgc = DMatrix::from_fn(2, p, |r, c| l.h[r][2 + c]);
            if !fixed_intrinsics {
                let gi_d = DMatrix::from_fn(2, 2, |r, c| gi[(r, c)]);
                let e = &gi_d * &hgc; // 2 x p
                sm -= hgc.transpose() * &e;
                let gb = gi * bg;
                sv -= hgc.transpose() * nalgebra::DVector::from_column_slice(&[gb.x, gb.y]);
            }
            cache.push((gi, bg, hgc));
        }
        let dc = if fixed_intrinsics {
            nalgebra::DVector::zeros(p)
        } else {
            let chol = sm.cholesky()?;
            chol.solve(&sv)
        };
        let dg = cache
            .iter()
            .map(|(gi, bg, hgc)| {
                let c = hgc * &dc;
                gi * (bg - Vector2::new(c[0], c[1]))
            })
            .collect();
        let mut out = [0.0; 2];
        out[..p].copy_from_slice(dc.as_slice());
        Some((dg, out))
    }

    pub fn apply(&self, s: &State, dg: &[Vector2<f64>], dc: [f64; 2]) -> State {
        State {
            ups: s.ups.iter().zip(dg).map(|(u, d)| sphere_plus(u, d)).collect(),
            l: (s.l + dc[0]).clamp(self.l_range.0, self.l_range.1),
            k: if self.p() == 2 { (s.k + dc[1]).clamp(self.k_range.0, self.k_range.1) } else { s.k },
        }
    }

    /// Accept/reject Marquardt from `s0`. Returns (state, cost, iterations, termination).
    /// The candidate is linearised together with its cost (one pass over the pixels per
    /// iteration; a rejected step wastes its Jacobians, accepted ones are the rule).
    pub fn lm(
        &self,
        views: &[View],
        s0: State,
        max_iterations: usize,
        fixed_intrinsics: bool,
    ) -> (State, f64, usize, Termination) {
        let mut s = s0;
        let (mut cost, mut lins) = self.build(views, &s, false);
        let mut lam = self.lambda0;
        let mut term = Termination::MaxIterations;
        let mut it = 0;
        while it < max_iterations {
            it += 1;
            let Some((dg, dc)) = self.step(&lins, &s, lam, fixed_intrinsics) else {
                lam *= 10.0;
                if lam > 1e7 {
                    term = Termination::DampingSaturated;
                    break;
                }
                continue;
            };
            let cand = self.apply(&s, &dg, dc);
            let (new, new_lins) = self.build(views, &cand, false);
            if new.is_finite() && new < cost {
                let rel = (cost - new) / cost.max(1e-300);
                let step2: f64 = dg.iter().map(|d| d.norm_squared()).sum::<f64>() + dc[0] * dc[0] + dc[1] * dc[1];
                s = cand;
                cost = new;
                lins = new_lins;
                lam = (lam / 10.0).max(1e-7);
                if rel < self.cost_tolerance {
                    term = Termination::CostConverged;
                    break;
                }
                if step2.sqrt() < self.step_tolerance {
                    term = Termination::StepConverged;
                    break;
                }
            } else {
                lam *= 10.0;
                if lam > 1e7 {
                    term = Termination::DampingSaturated;
                    break;
                }
            }
        }
        (s, cost, it, term)
    }

    /// Dense joint Gauss–Newton matrix H, sandwich bread B and meat M in (δ per view, ℓ, k),
    /// undamped, with intrinsics priors; view meats are multiplied by the view's inflation.
    pub fn joint_matrices(
        &self,
        views: &[View],
        s: &State,
    ) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, Vec<ViewLin>) {
        let (_, lins) = self.build(views, s, true);
        let (h, br, m) = self.assemble(views, &lins, s, None);
        (h, br, m, lins)
    }

    /// A view's meat before its inflation, with the noise floor: a view whose residuals are
    /// smaller than the stated field noise (`up_sigma`, `latitude_sigma`) gets the nominal
    /// information, not more. Fields rendered from a model (the classical extractor) fit
    /// exactly; their evidence is limited by the stated noise and the effective sample count.
    fn view_meat<'a>(&self, l: &'a ViewLin) -> &'a [[f64; 4]; 4] {
        let tr = |mm: &[[f64; 4]; 4]| (0..2 + self.p()).map(|a| mm[a][a]).sum::<f64>();
        if tr(&l.meat) < tr(&l.bread) { &l.bread } else { &l.meat }
    }

    /// Variance of log f from one view alone (its gravity free, the distortion held), sandwich
    /// form with the view's inflation; `None` when the view does not determine it.
    pub fn view_log_f_variance(&self, l: &ViewLin, v: &View) -> Option<f64> {
        let meat = self.view_meat(l);
        let b = nalgebra::Matrix3::from_fn(|r, c| l.bread[r][c]);
        let m = nalgebra::Matrix3::from_fn(|r, c| meat[r][c] * v.inflation);
        let bi = b.try_inverse()?;
        let var = (bi * m * bi)[(2, 2)];
        (var.is_finite() && var > 0.0).then_some(var)
    }

    /// [`Settings::joint_matrices`] from the views' linearisations, each view's meat further
    /// multiplied by `extra[i]` when given (a focal σ floor).
    pub fn assemble(
        &self,
        views: &[View],
        lins: &[ViewLin],
        s: &State,
        extra: Option<&[f64]>,
    ) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        let p = self.p();
        let n = views.len();
        let dim = 2 * n + p;
        let mut h = DMatrix::zeros(dim, dim);
        let mut m = DMatrix::zeros(dim, dim);
        let mut br = DMatrix::zeros(dim, dim);
        for (i, (l, v)) in lins.iter().zip(views).enumerate() {
            let idx = |a: usize| if a < 2 { 2 * i + a } else { 2 * n + a - 2 };
            let inflation = v.inflation * extra.map_or(1.0, |e| e[i]);
            let meat = self.view_meat(l);
            for a in 0..2 + p {
                for b in 0..2 + p {
                    h[(idx(a), idx(b))] += l.h[a][b];
                    br[(idx(a), idx(b))] += l.bread[a][b];
                    m[(idx(a), idx(b))] += meat[a][b] * inflation;
                }
            }
        }
        let (_, hp, _) = self.intrinsics_prior(s.l, s.k);
        for a in 0..p {
            for b in 0..p {
                h[(2 * n + a, 2 * n + b)] += hp[a][b];
                m[(2 * n + a, 2 * n + b)] += hp[a][b];
                br[(2 * n + a, 2 * n + b)] += hp[a][b];
            }
        }
        (h, br, m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fields::{FieldObservation, prepare};
    use calib_core::camera::up_from_roll_pitch;
    use calib_synth::perspective::{FieldCameraKind, FieldNoise, random_scene};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn views(kind: FieldCameraKind) -> Vec<View> {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let sc = random_scene(kind, 2, 320, 240, &mut rng);
        let noise = FieldNoise {
            up_sigma_rad: 2f64.to_radians(),
            latitude_sigma_rad: 2f64.to_radians(),
            outlier_fraction: 0.2,
        };
        sc.fields(40, 30, &noise, &mut rng)
            .into_iter()
            .map(|f| prepare(&FieldObservation::new(320, 240, f), [159.5, 119.5]).unwrap())
            .collect()
    }

    fn settings(model: FieldModel, loss: RobustLoss, use_up: bool, use_lat: bool) -> Settings {
        Settings {
            model,
            sigma_up: 1f64.to_radians(),
            sigma_lat: 1f64.to_radians(),
            loss,
            use_up,
            use_lat,
            intrinsics_prior: None,
            l_range: (3.0, 8.0),
            k_range: model.distortion_range(),
            cost_tolerance: 1e-9,
            step_tolerance: 1e-9,
            lambda0: 0.1,
        }
    }

    fn reference(st: &Settings, v: &View, u: &Vector3<f64>, l: f64, k: f64, jac: bool) -> ViewLin {
        match st.model {
            FieldModel::Pinhole => st.lin_view_n::<3, 0>(v, u, l, k, jac, false),
            FieldModel::SimpleRadial => st.lin_view_n::<4, 1>(v, u, l, k, jac, false),
            FieldModel::Division => st.lin_view_n::<4, 2>(v, u, l, k, jac, false),
            FieldModel::Ucm => st.lin_view_n::<4, 3>(v, u, l, k, jac, false),
        }
    }

    /// Every model with a distortion it supports, for the kernel equivalence tests.
    const KERNEL_CASES: [(FieldCameraKind, FieldModel, f64); 4] = [
        (FieldCameraKind::Pinhole, FieldModel::Pinhole, 0.0),
        (FieldCameraKind::SimpleRadial, FieldModel::SimpleRadial, -0.1),
        (FieldCameraKind::Division, FieldModel::Division, -0.2),
        (FieldCameraKind::Ucm, FieldModel::Ucm, 0.5),
    ];
    /// Every loss, for the kernel equivalence tests.
    const KERNEL_LOSSES: [RobustLoss; 3] =
        [RobustLoss::Huber { k: 1.0 }, RobustLoss::Trivial, RobustLoss::Cauchy { c: 3.0 }];

    /// The specialised kernels give the generic kernel's sums up to rounding in ρ (the
    /// Huber ρ from the squared residual instead of the square of its root: ~1e-16
    /// relative); 1e-12 relative leaves room for that and nothing else.
    #[test]
    fn fast_kernels_match_the_generic_kernel() {
        let mut compared = 0;
        for (kind, model, k) in KERNEL_CASES {
            let vs = views(kind);
            for loss in KERNEL_LOSSES {
                for (use_up, use_lat) in [(true, true), (true, false), (false, true)] {
                    let st = settings(model, loss, use_up, use_lat);
                    for (i, v) in vs.iter().enumerate() {
                        // Off the truth (large residuals, Huber outliers) and a wide focal.
                        let u = up_from_roll_pitch(0.1 * i as f64 - 0.2, 0.3);
                        for l in [200f64.ln(), 400f64.ln()] {
                            for jac in [false, true] {
                                let a = st.lin_view(v, &u, l, k, jac, false);
                                let b = reference(&st, v, &u, l, k, jac);
                                let close = |x: f64, y: f64| (x - y).abs() <= 1e-12 * (1.0 + x.abs().max(y.abs()));
                                assert_eq!(a.used, b.used);
                                assert!(close(a.cost, b.cost), "{model:?} {loss:?}: {} vs {}", a.cost, b.cost);
                                for r in 0..4 {
                                    assert!(close(a.g[r], b.g[r]), "{model:?} {loss:?} g[{r}]");
                                    for c in 0..4 {
                                        assert!(close(a.h[r][c], b.h[r][c]), "{model:?} {loss:?} h[{r}][{c}]");
                                    }
                                }
                                compared += 1;
                            }
                        }
                    }
                }
            }
        }
        assert_eq!(compared, 4 * 3 * 3 * 2 * 2 * 2);
    }

    /// The shared-grid kernel gives the generic kernel's sums up to rounding: the sums run in
    /// another order (lanes, tiles) and the up term is formed as the rank-one s·sᵀ (exact
    /// for a unit predicted direction, which is unit to ~ε), which changes each by at most
    /// ~n·ε·Σ|terms|
    /// (n = 1200 pixels, ε = 1.1e-16). Σ|terms| is bounded by √(h_rr h_cc) for h and by
    /// √(h_rr · 2·cost) for g (Cauchy–Schwarz), so 1e-10 of those bounds leaves a margin of
    /// ~100 over the worst case and catches any formula error.
    #[test]
    fn grid_kernel_matches_the_generic_kernel() {
        let mut compared = 0;
        for (kind, model, k) in KERNEL_CASES {
            let vs = views(kind);
            assert!(vs.iter().all(|v| v.dense.is_some()));
            for loss in KERNEL_LOSSES {
                for (use_up, use_lat) in [(true, true), (true, false), (false, true)] {
                    let st = settings(model, loss, use_up, use_lat);
                    let ups: Vec<Vector3<f64>> =
                        (0..vs.len()).map(|i| up_from_roll_pitch(0.1 * i as f64 - 0.2, 0.3)).collect();
                    for l in [200f64.ln(), 400f64.ln()] {
                        let s = State { ups: ups.clone(), l, k };
                        for jac in [false, true] {
                            let got = st.lin_views_grid(&vs, &ups, &s, jac);
                            for ((a, v), u) in got.iter().zip(&vs).zip(&ups) {
                                let b = reference(&st, v, u, l, k, jac);
                                assert_eq!(a.used, b.used, "{model:?} {loss:?}");
                                let tol_c = 1e-10 * (1.0 + b.cost.abs());
                                assert!(
                                    (a.cost - b.cost).abs() <= tol_c,
                                    "{model:?} {loss:?}: {} vs {}",
                                    a.cost,
                                    b.cost
                                );
                                for r in 0..4 {
                                    let tol_g = 1e-10 * (1.0 + (b.h[r][r] * 2.0 * b.cost).abs().sqrt());
                                    assert!(
                                        (a.g[r] - b.g[r]).abs() <= tol_g,
                                        "{model:?} {loss:?} g[{r}]: {} vs {}",
                                        a.g[r],
                                        b.g[r]
                                    );
                                    for c in 0..4 {
                                        let tol_h = 1e-10 * (1.0 + (b.h[r][r] * b.h[c][c]).abs().sqrt());
                                        assert!(
                                            (a.h[r][c] - b.h[r][c]).abs() <= tol_h,
                                            "{model:?} {loss:?} h[{r}][{c}]: {} vs {}",
                                            a.h[r][c],
                                            b.h[r][c]
                                        );
                                    }
                                }
                                compared += 1;
                            }
                        }
                    }
                }
            }
        }
        assert_eq!(compared, 4 * 3 * 3 * 2 * 2 * 2);
    }
}
