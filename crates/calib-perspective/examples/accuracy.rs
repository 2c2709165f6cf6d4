//! Monte-Carlo accuracy study on synthetic fields (spec §6.4): 1° noise, 10 % outliers,
//! 80x60 fields of a 640x480 image, all four models, N = 1 and 5 views.
//!
//! `cargo run --release -p calib-perspective --example accuracy -- [seeds]`
#![allow(clippy::unwrap_used, clippy::expect_used)] // study binary on generated data: abort loudly
use calib_perspective::{Calibrator, Config, FieldModel, FieldObservation, PerspectiveFields, RobustLoss};
use calib_synth::perspective::{FieldCameraKind, FieldNoise, random_scene};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn obs(f: &PerspectiveFields) -> FieldObservation {
    FieldObservation::new(640, 480, f.clone())
}

fn pct(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    let seeds: u64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(50);
    let loss = match std::env::args().nth(2).as_deref() {
        Some("cauchy") => RobustLoss::Cauchy { c: 1.0 },
        Some("huber2") => RobustLoss::Huber { k: 2.0 },
        Some("tukey") => RobustLoss::Tukey { c: 6.0 },
        _ => RobustLoss::Huber { k: 1.0 },
    };
    println!("loss {loss:?}");
    let noise =
        FieldNoise { up_sigma_rad: 1f64.to_radians(), latitude_sigma_rad: 1f64.to_radians(), outlier_fraction: 0.1 };
    for (kind, model) in [
        (FieldCameraKind::Pinhole, FieldModel::Pinhole),
        (FieldCameraKind::SimpleRadial, FieldModel::SimpleRadial),
        (FieldCameraKind::Division, FieldModel::Division),
        (FieldCameraKind::Ucm, FieldModel::Ucm),
    ] {
        for n in [1usize, 5] {
            let (mut ev, mut eg, mut ek, mut it, mut sv) = (vec![], vec![], vec![], vec![], vec![]);
            let (mut ee, mut wrong_basin, mut et, mut se) = (vec![], 0, vec![], vec![]);
            let mut fails = 0;
            for seed in 0..seeds {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let sc = random_scene(kind, 5, 640, 480, &mut rng);
                let fields = sc.fields(80, 60, &noise, &mut rng);
                let mut cal = Calibrator::new(Config { model, loss, ..Config::default() }).unwrap();
                for f in fields.iter().take(n) {
                    cal.push(&obs(f)).unwrap();
                }
                let rep = cal.solve().unwrap();
                let Some(vfov) = rep.estimate.vfov_rad else {
                    fails += 1;
                    continue;
                };
                ev.push((vfov - sc.vfov_rad()).abs().to_degrees());
                for (v, u) in rep.estimate.views.iter().zip(&sc.ups) {
                    eg.push(v.up_in_camera.dot(u).clamp(-1.0, 1.0).acos().to_degrees());
                }
                if let Some(un) = &rep.uncertainty {
                    sv.push(un.vfov_rad.to_degrees());
                }
                ek.push((rep.estimate.distortion - sc.distortion()).abs());
                if let Some(e) = rep.estimate.edge_vfov_rad {
                    ee.push((e - sc.edge_vfov_rad()).abs().to_degrees());
                }
                if let Some(un) = &rep.uncertainty {
                    se.push(un.edge_vfov_rad.to_degrees());
                }
                // The same fields solved from the ground truth: a lower cost there means the
                // normal solve ended in a wrong basin; the same minimum means the error is the
                // information limit of the fields.
                let truth = cal.solve_from(sc.focal_px(), sc.distortion(), &sc.ups[..n]).unwrap();
                if truth.final_cost < rep.final_cost * (1.0 - 1e-6) {
                    wrong_basin += 1;
                }
                if let Some(v) = truth.estimate.vfov_rad {
                    et.push((v - sc.vfov_rad()).abs().to_degrees());
                }
                it.push(rep.iterations as f64);
            }
            let succ = ev.iter().filter(|a| **a < 1.0).count();
            let gbad = eg.iter().filter(|a| **a >= 1.0).count();
            println!(
                "{:13} N={n}: vfov<1° {succ}/{seeds}, views with gravity>=1° {gbad} (unobservable {fails})  vfov err median {:.4}° p90 {:.4}° max {:.3}°  gravity err median {:.4}° p90 {:.4}° max {:.3}°  |dk| median {:.4}  iters median {}  predicted sigma_vfov median {:.4}°",
                model.name(),
                pct(&mut ev.clone(), 0.5),
                pct(&mut ev.clone(), 0.9),
                pct(&mut ev, 1.0),
                pct(&mut eg.clone(), 0.5),
                pct(&mut eg.clone(), 0.9),
                pct(&mut eg, 1.0),
                pct(&mut ek, 0.5),
                pct(&mut it, 0.5),
                pct(&mut sv, 0.5)
            );
            println!(
                "{:13}      edge-to-edge vfov err median {:.4}° p90 {:.4}° predicted sigma median {:.4}°; solved from the truth: vfov err median {:.4}°, lower cost than the normal solve in {wrong_basin}/{seeds}",
                "",
                pct(&mut ee.clone(), 0.5),
                pct(&mut ee, 0.9),
                pct(&mut se, 0.5),
                pct(&mut et, 0.5)
            );
        }
    }
}
