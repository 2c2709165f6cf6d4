//! Monte-Carlo check of the predicted standard deviations: one fixed scene, many noise
//! draws; prints bias, empirical spread and the mean predicted σ of vfov, gravity and k.
//!
//! `cargo run --release -p calib-perspective --example mc_covariance -- [draws] [outlier_fraction] [model]`
#![allow(clippy::unwrap_used, clippy::expect_used)] // study binary on generated data: abort loudly
use calib_core::camera::{Camera, Division, Pinhole, up_from_roll_pitch};
use calib_perspective::{Calibrator, Config, FieldModel, FieldObservation};
use calib_synth::perspective::{FieldGrid, FieldNoise, perspective_fields};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn main() {
    let mut args = std::env::args().skip(1);
    let draws: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(100);
    let outl: f64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(0.1);
    let division = args.next().as_deref() == Some("division");
    let f = 240.0 / (30f64.to_radians()).tan();
    let pin = Pinhole { fx: f, fy: f, cx: 319.5, cy: 239.5 };
    let (cam, model): (Camera, _) = if division {
        (Division { k_matrix: pin, lambda: -0.2 }.into(), FieldModel::Division)
    } else {
        (pin.into(), FieldModel::Pinhole)
    };
    let ups = [up_from_roll_pitch(0.17, 0.35), up_from_roll_pitch(-0.3, -0.2)];
    let noise =
        FieldNoise { up_sigma_rad: 1f64.to_radians(), latitude_sigma_rad: 1f64.to_radians(), outlier_fraction: outl };
    let (mut ev, mut eg, mut ek, mut sv, mut sg, mut sk) = (vec![], vec![], vec![], vec![], vec![], vec![]);
    for d in 0..draws {
        let mut rng = ChaCha8Rng::seed_from_u64(1000 + d);
        let mut cal = Calibrator::new(Config { model, ..Config::default() }).unwrap();
        for u in &ups {
            let fl = perspective_fields(
                &cam,
                u,
                &FieldGrid { image_width: 640, image_height: 480, field_width: 80, field_height: 60 },
                &noise,
                &mut rng,
            );
            cal.push(&FieldObservation::new(640, 480, fl)).unwrap();
        }
        let r = cal.solve().unwrap();
        let un = r.uncertainty.unwrap();
        ev.push((r.estimate.vfov_rad.unwrap() - 60f64.to_radians()).to_degrees());
        // Signed pitch error of view 0 as the gravity scalar.
        eg.push((r.estimate.views[0].pitch_rad - 0.35).to_degrees());
        ek.push(r.estimate.distortion - if division { -0.2 } else { 0.0 });
        sv.push(un.vfov_rad.to_degrees());
        sg.push(un.views[0].pitch_rad.to_degrees());
        sk.push(un.distortion);
    }
    let stats = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (m, (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt())
    };
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    for (name, e, s) in [("vfov deg", &ev, &sv), ("pitch0 deg", &eg, &sg), ("k", &ek, &sk)] {
        let (b, sd) = stats(e);
        println!("{name:10}: bias {b:+.5} empirical sd {sd:.5} predicted sd {:.5} ratio {:.3}", mean(s), mean(s) / sd);
    }
}
