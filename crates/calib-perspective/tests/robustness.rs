//! Covariance honesty, degeneracy reporting, priors and bad input.
#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns
mod common;

use calib_core::camera::{Camera, Pinhole, up_from_roll_pitch};
use calib_perspective::{Calibrator, Config, Error, FieldModel, FocalPrior, GravityPrior, Observability};
use calib_synth::perspective::{FieldGrid, FieldNoise, perspective_fields};
use common::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn camera() -> Camera {
    // vfov 60° at 640x480.
    let f = 240.0 / 30f64.to_radians().tan();
    Pinhole { fx: f, fy: f, cx: 319.5, cy: 239.5 }.into()
}

#[test]
fn predicted_sigmas_match_monte_carlo_spread() {
    let ups = [up_from_roll_pitch(0.17, 0.35), up_from_roll_pitch(-0.3, -0.2)];
    let draws = 60;
    let (mut ev, mut ep, mut sv, mut sp) = (vec![], vec![], vec![], vec![]);
    for d in 0..draws {
        let mut rng = ChaCha8Rng::seed_from_u64(1000 + d);
        let mut cal = Calibrator::new(Config::default()).unwrap();
        for u in &ups {
            let f = perspective_fields(
                &camera(),
                u,
                &FieldGrid { image_width: IMAGE_W, image_height: IMAGE_H, field_width: 40, field_height: 30 },
                &acceptance_noise(),
                &mut rng,
            );
            cal.push(&obs(&f)).unwrap();
        }
        let r = cal.solve().unwrap();
        let un = r.uncertainty.unwrap();
        ev.push(r.estimate.vfov_rad.unwrap() - 60f64.to_radians());
        ep.push(r.estimate.views[0].pitch_rad - 0.35);
        sv.push(un.vfov_rad);
        sp.push(un.views[0].pitch_rad);
    }
    let sd = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
    };
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    for (name, e, s) in [("vfov", &ev, &sv), ("pitch", &ep, &sp)] {
        let ratio = mean(s) / sd(e);
        // The issue asks for 20 %; the empirical σ of 60 draws has a sampling error of
        // 1/sqrt(2·59) ≈ 9 %, so the band here is 0.8/1.09 .. 1.2·1.09. The 400-draw
        // example (mc_covariance) gives the tighter figure in the report.
        assert!((0.73..1.31).contains(&ratio), "{name}: predicted/empirical sigma = {ratio}");
    }
}

#[test]
fn up_field_alone_reports_unobservable_focal() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let noise = acceptance_noise();
    let fields: Vec<_> = [(0.1, 0.3), (-0.2, -0.1)]
        .iter()
        .map(|&(r, p)| {
            perspective_fields(
                &camera(),
                &up_from_roll_pitch(r, p),
                &FieldGrid { image_width: IMAGE_W, image_height: IMAGE_H, field_width: 40, field_height: 30 },
                &noise,
                &mut rng,
            )
        })
        .collect();
    // (a) latitude disabled in the config, (b) latitude confidences all zero.
    for variant in 0..2 {
        let cfg = Config { use_latitude: variant == 1, ..Config::default() };
        let mut cal = Calibrator::new(cfg).unwrap();
        for f in &fields {
            let mut o = obs(f);
            if variant == 1 {
                o.fields.latitude_confidence.iter_mut().for_each(|c| *c = 0.0);
            }
            cal.push(&o).unwrap();
        }
        assert!(!cal.progress().focal_expected_observable);
        let r = cal.solve().unwrap();
        assert!(matches!(r.observability, Observability::FocalUnobservable { .. }), "{:?}", r.observability);
        assert_eq!(r.estimate.focal_px, None);
        assert!(r.estimate.camera().is_none() && r.uncertainty.is_none());
        // Roll is still determined by the vertical vanishing point (1° noise, 1200 px).
        assert!((r.estimate.views[0].roll_rad - 0.1).abs() < 0.5f64.to_radians());
    }
    // (c) The same up fields with an IMU gravity prior fix the focal length (spec §3.3).
    let mut cal = Calibrator::new(Config { use_latitude: false, ..Config::default() }).unwrap();
    for (f, (r, p)) in fields.iter().zip([(0.1, 0.3), (-0.2, -0.1)]) {
        let mut o = obs(f);
        o.gravity_prior =
            Some(GravityPrior { gravity_in_camera: -up_from_roll_pitch(r, p), sigma_rad: 0.1f64.to_radians() });
        cal.push(&o).unwrap();
    }
    let r = cal.solve().unwrap();
    assert_eq!(r.observability, Observability::Observable);
    // True vfov 60°; with a 0.1° gravity prior and 1° noise the focal is known to ~0.5 %.
    let vfov = r.estimate.vfov_rad.unwrap().to_degrees();
    assert!((vfov - 60.0).abs() < 1.0, "vfov {vfov}");
    // (d) A focal prior alone also makes the problem observable and is respected.
    let mut cal = Calibrator::new(Config {
        use_latitude: false,
        focal_prior: Some(FocalPrior { focal_px: 400.0, sigma_px: 1.0 }),
        ..Config::default()
    })
    .unwrap();
    cal.push(&obs(&fields[0])).unwrap();
    let r = cal.solve().unwrap();
    assert!((r.estimate.focal_px.unwrap() - 400.0).abs() < 3.0);
}

#[test]
fn bad_input_gives_reasons_not_panics() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let f = perspective_fields(
        &camera(),
        &up_from_roll_pitch(0.0, 0.2),
        &FieldGrid { image_width: IMAGE_W, image_height: IMAGE_H, field_width: 40, field_height: 30 },
        &FieldNoise::none(),
        &mut rng,
    );
    let mut cal = Calibrator::new(Config::default()).unwrap();
    assert!(matches!(cal.solve(), Err(Error::NoViews)));
    // All NaN.
    let mut o = obs(&f);
    o.fields.up.iter_mut().for_each(|u| *u = [f32::NAN, f32::NAN]);
    o.fields.latitude.iter_mut().for_each(|l| *l = f32::NAN);
    assert!(matches!(cal.push(&o), Err(Error::TooFewPixels { valid: 0, non_finite: 1200, .. })));
    // Some NaN: masked and counted.
    let mut o = obs(&f);
    for i in 0..100 {
        o.fields.up[i] = [f32::NAN, 0.0];
        o.fields.latitude[i] = f32::NAN;
    }
    let acc = cal.push(&o).unwrap();
    assert_eq!(acc.pixels_rejected, 100);
    let r = cal.solve().unwrap();
    assert!((r.estimate.vfov_rad.unwrap().to_degrees() - 60.0).abs() < 0.01, "noise-free fields");
    // Field resolution that is not the image scaled by one factor.
    let mut o = obs(&f);
    o.image_height = 500;
    let mut fresh = Calibrator::new(Config::default()).unwrap();
    assert!(matches!(fresh.push(&o), Err(Error::ResolutionMismatch { .. })));
    // Buffer length mismatch.
    let mut o = obs(&f);
    o.fields.latitude.pop();
    assert!(matches!(cal.push(&o), Err(Error::FieldBufferSize { what: "latitude", .. })));
    // Zero-sized field.
    let mut o = obs(&f);
    o.fields.width = 0;
    assert!(cal.push(&o).is_err());
    // A different image size than the first view.
    let mut o = obs(&f);
    o.image_width = 320;
    o.image_height = 240;
    assert!(matches!(cal.push(&o), Err(Error::ImageSizeChanged { .. })));
    // Bad config values.
    assert!(Calibrator::new(Config { up_sigma: f64::NAN, ..Config::default() }).is_err());
    assert!(Calibrator::new(Config { vfov_range_deg: (100.0, 10.0), ..Config::default() }).is_err());
    assert!(Calibrator::new(Config { use_up: false, use_latitude: false, ..Config::default() }).is_err());
    // A bad gravity prior.
    let mut o = obs(&f);
    o.gravity_prior = Some(GravityPrior { gravity_in_camera: nalgebra::Vector3::zeros(), sigma_rad: 0.1 });
    assert!(cal.push(&o).is_err());
    // The calibrator still works after all the rejections.
    assert_eq!(cal.progress().views, 1);
    let _ = FieldModel::Pinhole;
}

/// The σ floors an extractor announces for its competing readings: the gravity floor raises
/// the view's reported gravity σ, the focal floor the focal σ of a view solved alone, neither
/// changes an estimate; with several views the focal floor is left to their agreement; a
/// bad floor is refused by name.
#[test]
fn gravity_and_focal_sigma_floors() {
    let fields = |u: &nalgebra::Vector3<f64>, seed: u64| {
        let grid = FieldGrid { image_width: IMAGE_W, image_height: IMAGE_H, field_width: 40, field_height: 30 };
        perspective_fields(&camera(), u, &grid, &acceptance_noise(), &mut ChaCha8Rng::seed_from_u64(seed))
    };
    let solve = |views: &[calib_perspective::FieldObservation]| {
        let mut cal = Calibrator::new(Config::default()).unwrap();
        for v in views {
            cal.push(v).unwrap();
        }
        cal.solve().unwrap()
    };
    let (u1, u2) = (up_from_roll_pitch(0.1, 0.3), up_from_roll_pitch(-0.2, -0.25));
    let plain = solve(&[obs(&fields(&u1, 1))]);
    let floored = solve(&[obs(&fields(&u1, 1)).with_gravity_sigma_floor(0.05).with_focal_sigma_floor(0.1)]);
    let (p, q) = (plain.uncertainty.unwrap(), floored.uncertainty.unwrap());
    let f = plain.estimate.focal_px.unwrap();
    assert_eq!(plain.estimate.focal_px, floored.estimate.focal_px, "a floor changes no estimate");
    assert_eq!(plain.estimate.views[0].up_in_camera, floored.estimate.views[0].up_in_camera);
    assert!(p.views[0].gravity_rad < 0.01 && p.focal_px / f < 0.02, "the floors must bite: {p:?}");
    assert!((q.views[0].gravity_rad - 0.05).abs() < 1e-6, "gravity σ {} vs floor 0.05", q.views[0].gravity_rad);
    assert!((q.focal_px / f - 0.1).abs() < 1e-3, "focal σ {} vs floor 0.1", q.focal_px / f);

    let two = [obs(&fields(&u1, 1)), obs(&fields(&u2, 2))];
    let plain = solve(&two).uncertainty.unwrap();
    let floored =
        solve(&two.map(|o| o.with_focal_sigma_floor(0.1).with_gravity_sigma_floor(0.05))).uncertainty.unwrap();
    assert_eq!(plain.focal_px, floored.focal_px, "with two views the focal floor is not applied");
    assert!(floored.views.iter().all(|v| (v.gravity_rad - 0.05).abs() < 1e-6));

    let mut cal = Calibrator::new(Config::default()).unwrap();
    let e = cal.push(&obs(&fields(&u1, 1)).with_gravity_sigma_floor(f64::NAN)).unwrap_err();
    assert!(matches!(e, Error::InvalidConfig { field: "gravity_sigma_floor", .. }), "{e}");
    let e = cal.push(&obs(&fields(&u1, 1)).with_focal_sigma_floor(-1.0)).unwrap_err();
    assert!(matches!(e, Error::InvalidConfig { field: "focal_sigma_floor", .. }), "{e}");
}
