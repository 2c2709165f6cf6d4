//! Monte Carlo study in the layout of spec C.10 (benign data, n = 100, 20 seeds per row), plus
//! the hard case (anisotropic noise, n = 10, tilt <= 70 deg, M = 24) raw init vs ML.
//! Run: `cargo run --release -p calib-imu --example monte_carlo`
use calib_imu::{Calibrator, Config, Estimate, SetStats, TimedVector};
use calib_synth::imu::{ImuScenario, ImuSets, ImuTruth, generate_sets};
use nalgebra::{Matrix3, SymmetricEigen, UnitQuaternion, Vector3, Vector4};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn inv_sqrt(c: &Matrix3<f64>) -> Matrix3<f64> {
    let e = SymmetricEigen::new(*c);
    e.eigenvectors * Matrix3::from_diagonal(&e.eigenvalues.map(|v| 1.0 / v.sqrt())) * e.eigenvectors.transpose()
}

fn c7(est: &Estimate, t: &ImuTruth) -> (f64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (wa, wm) = (inv_sqrt(&t.accel_cov), inv_sqrt(&t.mag_cov));
    let me = Vector3::new(est.dip_rad.cos(), 0.0, est.dip_rad.sin());
    let mt = Vector3::new(t.dip_rad.cos(), 0.0, t.dip_rad.sin());
    let (mut sa, mut sm, n) = (0.0, 0.0, 2000);
    for _ in 0..n {
        let q = loop {
            let v = Vector4::from_fn(|_, _| rng.random::<f64>() * 2.0 - 1.0);
            if v.norm() <= 1.0 && v.norm() > 0.05 {
                break UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(v));
            }
        };
        let g = Vector3::z();
        sa += (wa * (est.accel_gain * (q * g) + est.accel_bias - t.accel_gain * (q * g) - t.accel_bias)).norm_squared();
        sm += (wm * (est.mag_gain * (q * me) + est.mag_bias - t.mag_gain * (q * mt) - t.mag_bias)).norm_squared();
    }
    ((sa / (3.0 * n as f64)).sqrt(), (sm / (3.0 * n as f64)).sqrt())
}

fn solve(data: &ImuSets, cfg: Config) -> Option<calib_imu::Report> {
    let mut c = Calibrator::new(cfg).ok()?;
    for (a, m) in &data.sets {
        let tv = |v: &[Vector3<f64>]| v.iter().map(|v| TimedVector { t_s: 0.0, v: *v }).collect::<Vec<_>>();
        c.push_set(SetStats::from_samples(&tv(a), &tv(m), 0.0, 1.0)?).ok()?;
    }
    c.solve().ok()
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    calib_core::stats::percentile(v, p).unwrap_or(f64::NAN)
}

fn main() {
    println!(
        "| M | acc RMS [sigma] med (p90) | mag RMS [sigma] med (p90) | dip err [deg] med | orient. err [deg] med | trace ratio acc / mag (min-max) | sweeps med | ms med |"
    );
    for m in [9usize, 12, 24, 48] {
        let (mut a, mut mm, mut d, mut o, mut tra, mut trm, mut sw, mut ms) =
            (vec![], vec![], vec![], vec![], vec![], vec![], vec![], vec![]);
        for seed in 0..20 {
            let data = generate_sets(&ImuScenario::benign(m, 100), 100, 1000 + seed);
            let t0 = std::time::Instant::now();
            let Some(rep) = solve(&data, Config::default()) else { continue };
            ms.push(t0.elapsed().as_secs_f64() * 1e3);
            let Some(est) = rep.estimate.as_ref() else { continue };
            let (ea, em) = c7(est, &data.truth);
            a.push(ea);
            mm.push(em);
            d.push((est.dip_rad - data.truth.dip_rad).abs().to_degrees());
            let used: Vec<usize> =
                rep.sets.iter().enumerate().filter(|(_, r)| r.status.is_ok()).map(|(i, _)| i).collect();
            let errs: Vec<f64> = est
                .body_from_earth
                .iter()
                .zip(&used)
                .map(|(q, &i)| q.angle_to(&data.truth.body_from_earth[i]).to_degrees())
                .collect();
            o.push(calib_core::stats::median(&errs).unwrap_or(f64::NAN));
            tra.push(est.accel_noise_cov.trace() / data.truth.accel_cov.trace());
            trm.push(est.mag_noise_cov.trace() / data.truth.mag_cov.trace());
            sw.push(rep.sweeps as f64);
        }
        println!(
            "| {m} | {:.3} ({:.3}) | {:.3} ({:.3}) | {:.4} | {:.3} | {:.3}-{:.3} / {:.3}-{:.3} | {:.0} | {:.1} |",
            pct(&mut a, 50.0),
            pct(&mut a, 90.0),
            pct(&mut mm, 50.0),
            pct(&mut mm, 90.0),
            pct(&mut d, 50.0),
            pct(&mut o, 50.0),
            pct(&mut tra, 0.0),
            pct(&mut tra, 100.0),
            pct(&mut trm, 0.0),
            pct(&mut trm, 100.0),
            pct(&mut sw, 50.0),
            pct(&mut ms, 50.0),
        );
    }
    let (mut ia, mut im, mut ma, mut mm, mut di, mut dm) = (vec![], vec![], vec![], vec![], vec![], vec![]);
    for seed in 0..30 {
        let data = generate_sets(&ImuScenario::hard(24, 10), 10, 2000 + seed);
        let (Some(r0), Some(r1)) = (
            solve(&data, Config { refine: false, max_outliers: 0, ..Config::default() }),
            solve(&data, Config { max_outliers: 0, ..Config::default() }),
        ) else {
            continue;
        };
        let (Some(e0), Some(e1)) = (r0.estimate, r1.estimate) else { continue };
        let (a0, m0) = c7(&e0, &data.truth);
        let (a1, m1) = c7(&e1, &data.truth);
        ia.push(a0);
        im.push(m0);
        ma.push(a1);
        mm.push(m1);
        di.push((e0.dip_rad - data.truth.dip_rad).abs().to_degrees());
        dm.push((e1.dip_rad - data.truth.dip_rad).abs().to_degrees());
    }
    println!(
        "hard case M=24 n=10 tilt<=70 (30 seeds): raw init acc {:.2} ({:.2}) mag {:.2} ({:.2}) dip {:.3} deg | ML acc {:.2} ({:.2}) mag {:.2} ({:.2}) dip {:.3} deg  [median (p90)]",
        pct(&mut ia, 50.0),
        pct(&mut ia, 90.0),
        pct(&mut im, 50.0),
        pct(&mut im, 90.0),
        pct(&mut di, 50.0),
        pct(&mut ma, 50.0),
        pct(&mut ma, 90.0),
        pct(&mut mm, 50.0),
        pct(&mut mm, 90.0),
        pct(&mut dm, 50.0),
    );
}
