//! Levenberg–Marquardt over (per-view up direction, shared log f and k) with a Schur
//! complement over the per-view gravity blocks (spec §4.3–4.7).
use nalgebra::{DMatrix, Matrix2, Vector2, Vector3};

use calib_core::robust::RobustLoss;

use crate::fields::View;
use crate::model::{FieldModel, UpFrame, eval_pixel};
use crate::sphere::{sphere_plus, tangent_basis};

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
        match self.model {
            FieldModel::Pinhole => self.lin_view_n::<3, 0>(v, u, l, k, jac, meat),
            FieldModel::SimpleRadial => self.lin_view_n::<4, 1>(v, u, l, k, jac, meat),
            FieldModel::Division => self.lin_view_n::<4, 2>(v, u, l, k, jac, meat),
            FieldModel::Ucm => self.lin_view_n::<4, 3>(v, u, l, k, jac, meat),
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
        let p = self.p();
        let n = views.len();
        let dim = 2 * n + p;
        let mut h = DMatrix::zeros(dim, dim);
        let mut m = DMatrix::zeros(dim, dim);
        let mut br = DMatrix::zeros(dim, dim);
        for (i, (l, v)) in lins.iter().zip(views).enumerate() {
            let idx = |a: usize| if a < 2 { 2 * i + a } else { 2 * n + a - 2 };
            // Noise floor: a view whose residuals are smaller than the stated field noise
            // (`up_sigma`, `latitude_sigma`) gets the nominal information, not more. Fields
            // rendered from a model (the classical extractor) fit exactly; their evidence is
            // limited by the stated noise and the effective sample count.
            let tr = |mm: &[[f64; 4]; 4]| (0..2 + p).map(|a| mm[a][a]).sum::<f64>();
            let below_floor = tr(&l.meat) < tr(&l.bread);
            for a in 0..2 + p {
                for b in 0..2 + p {
                    h[(idx(a), idx(b))] += l.h[a][b];
                    br[(idx(a), idx(b))] += l.bread[a][b];
                    let meat = if below_floor { l.bread[a][b] } else { l.meat[a][b] };
                    m[(idx(a), idx(b))] += meat * v.inflation;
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
        (h, br, m, lins)
    }
}
