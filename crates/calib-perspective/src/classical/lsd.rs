//! Line-segment detector after LSD (von Gioi et al., IPOL 2012): gradient level-line field,
//! pseudo-ordered region growing with an angle tolerance, rectangle approximation, density
//! refinement and a-contrario validation (NFA = N_tests · B(n, k, p) < 10^ε).
use calib_core::stats::ln_gamma;
use nalgebra::Vector2;

use super::{GrayImage, Segment};

/// Settings of the detector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct LsdParams {
    pub min_gradient: f64,
    pub angle_tolerance: f64,
    pub log_eps: f64,
    pub min_density: f64,
    pub min_length: f64,
}

const NOT_DEF: f32 = f32::NAN;

/// 2x2 gradient (LSD), at `(x + 0.5, y + 0.5)` of a lightly smoothed image.
fn gradients(img: &GrayImage, thr: f64) -> (Vec<f32>, Vec<f32>, f32) {
    let (w, h) = (img.width, img.height);
    // Separable [1 2 1]/4 smoothing (σ ≈ 0.7 px; LSD uses a σ = 0.75 Gaussian before 0.8 scaling).
    let mut tmp = vec![0f32; w * h];
    for y in 0..h {
        let r = &img.data[y * w..(y + 1) * w];
        for x in 0..w {
            let a = r[x.saturating_sub(1)];
            let c = r[(x + 1).min(w - 1)];
            tmp[y * w + x] = 0.25 * a + 0.5 * r[x] + 0.25 * c;
        }
    }
    let mut sm = vec![0f32; w * h];
    for y in 0..h {
        let (ya, yc) = (y.saturating_sub(1), (y + 1).min(h - 1));
        for x in 0..w {
            sm[y * w + x] = 0.25 * tmp[ya * w + x] + 0.5 * tmp[y * w + x] + 0.25 * tmp[yc * w + x];
        }
    }
    let mut mag = vec![0f32; w * h];
    let mut ang = vec![NOT_DEF; w * h];
    let mut maxm = 0f32;
    let thr = thr as f32;
    for y in 0..h - 1 {
        for x in 0..w - 1 {
            let a = sm[y * w + x];
            let b = sm[y * w + x + 1];
            let c = sm[(y + 1) * w + x];
            let d = sm[(y + 1) * w + x + 1];
            let com1 = d - a;
            let com2 = b - c;
            let gx = 0.5 * (com1 + com2);
            let gy = 0.5 * (com1 - com2);
            let m = (gx * gx + gy * gy).sqrt();
            mag[y * w + x] = m;
            if m > thr {
                ang[y * w + x] = gx.atan2(-gy);
                maxm = maxm.max(m);
            }
        }
    }
    (mag, ang, maxm)
}

fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::TAU);
    d.min(std::f64::consts::TAU - d)
}

/// Rectangle approximation of a region.
#[derive(Debug, Clone, Copy)]
struct Rect {
    c: Vector2<f64>,
    dir: Vector2<f64>,
    theta: f64,
    lmin: f64,
    lmax: f64,
    wmin: f64,
    wmax: f64,
    prec: f64,
}

impl Rect {
    fn length(&self) -> f64 {
        self.lmax - self.lmin
    }
    fn width(&self) -> f64 {
        (self.wmax - self.wmin).max(1.0)
    }
}

fn px_pos(i: usize, w: usize) -> Vector2<f64> {
    Vector2::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5)
}

fn region_to_rect(reg: &[usize], mag: &[f32], w: usize, reg_angle: f64, prec: f64) -> Rect {
    let (mut sw, mut mx, mut my) = (0.0, 0.0, 0.0);
    for &i in reg {
        let p = px_pos(i, w);
        let m = mag[i] as f64;
        sw += m;
        mx += m * p.x;
        my += m * p.y;
    }
    let c = Vector2::new(mx / sw.max(1e-300), my / sw.max(1e-300));
    let (mut ixx, mut iyy, mut ixy) = (0.0, 0.0, 0.0);
    for &i in reg {
        let d = px_pos(i, w) - c;
        let m = mag[i] as f64;
        ixx += m * d.y * d.y;
        iyy += m * d.x * d.x;
        ixy -= m * d.x * d.y;
    }
    // Smallest eigenvalue of the inertia matrix gives the main axis (LSD get_theta).
    let lambda = 0.5 * (ixx + iyy - ((ixx - iyy) * (ixx - iyy) + 4.0 * ixy * ixy).sqrt());
    let mut theta = if ixx.abs() > iyy.abs() { (lambda - ixx).atan2(ixy) } else { ixy.atan2(lambda - iyy) };
    if angle_diff(theta, reg_angle) > prec {
        theta += std::f64::consts::PI;
    }
    let dir = Vector2::new(theta.cos(), theta.sin());
    let (mut lmin, mut lmax, mut wmin, mut wmax) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for &i in reg {
        let d = px_pos(i, w) - c;
        let l = d.dot(&dir);
        let ww = -d.x * dir.y + d.y * dir.x;
        lmin = lmin.min(l);
        lmax = lmax.max(l);
        wmin = wmin.min(ww);
        wmax = wmax.max(ww);
    }
    Rect { c, dir, theta, lmin, lmax, wmin, wmax, prec }
}

/// log10 of the number of false alarms of `k` aligned pixels among `n` at precision `p`.
fn log_nfa(n: usize, k: usize, p: f64, log_nt: f64) -> f64 {
    if n == 0 || k == 0 {
        return log_nt;
    }
    if k > n {
        return f64::NEG_INFINITY;
    }
    let (nf, kf) = (n as f64, k as f64);
    let ln10 = std::f64::consts::LN_10;
    // First term of the binomial tail, then the ratio recursion (LSD nfa()).
    let ln_term =
        ln_gamma(nf + 1.0) - ln_gamma(kf + 1.0) - ln_gamma(nf - kf + 1.0) + kf * p.ln() + (nf - kf) * (1.0 - p).ln();
    let mut term = ln_term.exp();
    if term == 0.0 {
        // Underflow: the first term dominates.
        return log_nt + ln_term / ln10;
    }
    let mut tail = term;
    for i in (k + 1)..=n {
        let fi = i as f64;
        term *= (nf - fi + 1.0) / fi * p / (1.0 - p);
        tail += term;
        if term < tail * 1e-10 {
            break;
        }
    }
    log_nt + tail.log10()
}

fn rect_nfa(r: &Rect, ang: &[f32], w: usize, h: usize, log_nt: f64) -> f64 {
    let hw = r.width() / 2.0;
    let wc = (r.wmin + r.wmax) / 2.0;
    let corners = [(r.lmin, wc - hw), (r.lmin, wc + hw), (r.lmax, wc - hw), (r.lmax, wc + hw)];
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    let nrm = Vector2::new(-r.dir.y, r.dir.x);
    for (l, ww) in corners {
        let p = r.c + r.dir * l + nrm * ww;
        x0 = x0.min(p.x);
        x1 = x1.max(p.x);
        y0 = y0.min(p.y);
        y1 = y1.max(p.y);
    }
    let xs = (x0.floor().max(0.0) as usize)..=((x1.ceil() as usize).min(w.saturating_sub(2)));
    let ys = (y0.floor().max(0.0) as usize)..=((y1.ceil() as usize).min(h.saturating_sub(2)));
    let (mut n, mut k) = (0usize, 0usize);
    for y in ys {
        for x in xs.clone() {
            let d = Vector2::new(x as f64 + 0.5, y as f64 + 0.5) - r.c;
            let l = d.dot(&r.dir);
            let ww = d.dot(&nrm) - wc;
            if l < r.lmin || l > r.lmax || ww.abs() > hw {
                continue;
            }
            n += 1;
            let a = ang[y * w + x];
            if !a.is_nan() && angle_diff(a as f64, r.theta) <= r.prec {
                k += 1;
            }
        }
    }
    log_nfa(n, k, r.prec / std::f64::consts::PI, log_nt)
}

/// LSD rect_improve, simplified: finer precisions and thinner rectangles, keep the best NFA.
fn improve(r: Rect, ang: &[f32], w: usize, h: usize, log_nt: f64, log_eps: f64) -> (Rect, f64) {
    let mut best = (r, rect_nfa(&r, ang, w, h, log_nt));
    if best.1 < log_eps {
        // Already meaningful (LSD returns here too).
        return best;
    }
    let mut t = r;
    for _ in 0..3 {
        t.prec /= 2.0;
        let v = rect_nfa(&t, ang, w, h, log_nt);
        if v < best.1 {
            best = (t, v);
        }
    }
    let mut t = best.0;
    for _ in 0..4 {
        if t.wmax - t.wmin <= 1.5 {
            break;
        }
        t.wmin += 0.25;
        t.wmax -= 0.25;
        let v = rect_nfa(&t, ang, w, h, log_nt);
        if v < best.1 {
            best = (t, v);
        }
    }
    best
}

fn grow(
    seed: usize,
    ang: &[f32],
    used: &mut [bool],
    allowed: Option<&[bool]>,
    w: usize,
    h: usize,
    tol: f64,
) -> (Vec<usize>, f64) {
    let mut region = vec![seed];
    used[seed] = true;
    let a0 = ang[seed] as f64;
    let (mut sx, mut sy) = (a0.cos(), a0.sin());
    let mut theta = a0;
    let mut k = 0;
    while k < region.len() {
        let i = region[k];
        k += 1;
        let (x, y) = ((i % w) as i64, (i / w) as i64);
        for dy in -1..=1i64 {
            for dx in -1..=1i64 {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= w as i64 - 1 || ny >= h as i64 - 1 {
                    continue;
                }
                let j = ny as usize * w + nx as usize;
                if used[j] || allowed.is_some_and(|a| !a[j]) {
                    continue;
                }
                let a = ang[j];
                if a.is_nan() || angle_diff(a as f64, theta) > tol {
                    continue;
                }
                used[j] = true;
                region.push(j);
                sx += (a as f64).cos();
                sy += (a as f64).sin();
                theta = sy.atan2(sx);
            }
        }
    }
    (region, theta)
}

/// Detect segments.
pub(crate) fn detect(img: &GrayImage, prm: &LsdParams) -> Vec<Segment> {
    let (w, h) = (img.width, img.height);
    if w < 4 || h < 4 {
        return Vec::new();
    }
    let (mag, ang, maxm) = gradients(img, prm.min_gradient);
    let log_nt = 2.5 * ((w as f64).log10() + (h as f64).log10()) + 11f64.log10();
    let p = prm.angle_tolerance / std::f64::consts::PI;
    // Regions smaller than this cannot be meaningful even if fully aligned.
    let min_reg = (-log_nt / p.log10()).max(prm.min_length.min(8.0)) as usize;
    // Pseudo-ordering by gradient magnitude (1024 bins, strongest first).
    const BINS: usize = 1024;
    let bin = |m: f32| ((m / maxm.max(1e-12)) * BINS as f32).min(BINS as f32) as usize;
    // Counting sort, strongest bin first.
    let mut counts = vec![0usize; BINS + 2];
    for i in 0..w * h {
        if !ang[i].is_nan() {
            counts[BINS - bin(mag[i]) + 1] += 1;
        }
    }
    for b in 1..counts.len() {
        counts[b] += counts[b - 1];
    }
    let mut order = vec![0usize; counts[BINS + 1]];
    for i in 0..w * h {
        if !ang[i].is_nan() {
            let b = BINS - bin(mag[i]);
            order[counts[b]] = i;
            counts[b] += 1;
        }
    }
    let mut used = vec![false; w * h];
    let mut out = Vec::new();
    let mut allowed = vec![false; w * h];
    for &seed in &order {
        if used[seed] {
            continue;
        }
        let (mut reg, mut ra) = grow(seed, &ang, &mut used, None, w, h, prm.angle_tolerance);
        if reg.len() < min_reg {
            continue;
        }
        let mut rect = region_to_rect(&reg, &mag, w, ra, prm.angle_tolerance);
        let density = |reg: &[usize], r: &Rect| reg.len() as f64 / (r.length().max(1.0) * r.width());
        if density(&reg, &rect) < prm.min_density {
            // Refine 1: regrow from the seed with a tighter tolerance, inside the old region.
            for &i in &reg {
                allowed[i] = true;
                used[i] = false;
            }
            let (r2, a2) = grow(seed, &ang, &mut used, Some(&allowed), w, h, prm.angle_tolerance / 2.0);
            for &i in &reg {
                allowed[i] = false;
                used[i] = true;
            }
            reg = r2;
            ra = a2;
            if reg.len() < min_reg {
                continue;
            }
            rect = region_to_rect(&reg, &mag, w, ra, prm.angle_tolerance);
            // Refine 2: shrink the region around the seed until dense enough.
            let sp = px_pos(seed, w);
            let mut rad = reg.iter().map(|&i| (px_pos(i, w) - sp).norm()).fold(0.0, f64::max);
            while density(&reg, &rect) < prm.min_density && reg.len() >= min_reg {
                rad *= 0.75;
                reg.retain(|&i| (px_pos(i, w) - sp).norm() <= rad);
                if reg.len() < min_reg {
                    break;
                }
                rect = region_to_rect(&reg, &mag, w, ra, prm.angle_tolerance);
            }
            if reg.len() < min_reg || density(&reg, &rect) < prm.min_density {
                continue;
            }
        }
        if rect.length() < prm.min_length {
            continue;
        }
        let (r, lnfa) = improve(rect, &ang, w, h, log_nt, prm.log_eps);
        if lnfa >= prm.log_eps || r.length() < prm.min_length {
            continue;
        }
        let wc = (r.wmin + r.wmax) / 2.0;
        let nrm = Vector2::new(-r.dir.y, r.dir.x);
        let c = r.c + nrm * wc;
        out.push(Segment { p0: c + r.dir * r.lmin, p1: c + r.dir * r.lmax });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nfa_of_long_aligned_runs_is_tiny_and_of_noise_is_large() {
        let lnt = 2.5 * (640f64.log10() + 480f64.log10()) + 11f64.log10();
        // 100 of 100 aligned at p = 1/8: log10 B = 100 log10(1/8) = −90.3.
        assert!((log_nfa(100, 100, 0.125, lnt) - (lnt - 90.309)).abs() < 0.01);
        // 12 of 100 aligned is what chance gives: NFA ≫ 1.
        assert!(log_nfa(100, 12, 0.125, lnt) > 5.0);
        assert!((ln_gamma(5.0) - 24f64.ln()).abs() < 1e-10);
    }

    #[test]
    fn finds_the_edges_of_a_bright_bar_and_nothing_in_noise() {
        let (w, h) = (120, 90);
        let mut data = vec![50f32; w * h];
        for y in 20..70 {
            for x in 40..60 {
                data[y * w + x] = 200.0;
            }
        }
        let prm = LsdParams {
            min_gradient: 5.2,
            angle_tolerance: 22.5f64.to_radians(),
            log_eps: 0.0,
            min_density: 0.7,
            min_length: 10.0,
        };
        let segs = detect(&GrayImage { width: w, height: h, data }, &prm);
        // Two long vertical edges (x = 40, 60) of length ~50 and two horizontal ones of ~20.
        let vert: Vec<_> = segs.iter().filter(|s| (s.p1 - s.p0).y.abs() > 40.0).collect();
        assert_eq!(vert.len(), 2, "{segs:?}");
        for s in vert {
            let x = (s.p0.x + s.p1.x) / 2.0;
            assert!((x - 40.0).abs() < 1.0 || (x - 60.0).abs() < 1.0, "{s:?}");
        }
        // Pure noise (uniform ±20 grey levels, deterministic LCG): no meaningful segment.
        let mut state = 12345u64;
        let noise: Vec<f32> = (0..w * h)
            .map(|_| {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                100.0 + ((state >> 33) % 41) as f32 - 20.0
            })
            .collect();
        let segs = detect(&GrayImage { width: w, height: h, data: noise }, &prm);
        assert!(segs.len() <= 1, "noise gave {} segments", segs.len());
    }
}
