//! Tests of all camera models: analytic vs central-difference Jacobians, lift/project round
//! trips over the whole image, known values and CameraInfo conversion.
use nalgebra::{Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;

const W: f64 = 640.0;
const H: f64 = 480.0;

fn pin(f: f64) -> Pinhole {
    Pinhole::new(f, f * 1.01, 319.5, 241.0).unwrap()
}

/// One camera of every model with typical parameters (the fisheye with a shorter focal).
fn cameras() -> Vec<Camera> {
    vec![
        pin(500.0).into(),
        SimpleRadial::new(pin(500.0), -0.2).unwrap().into(),
        SimpleRadial::new(pin(500.0), 0.15).unwrap().into(),
        Division::new(pin(500.0), -0.3).unwrap().into(),
        Ucm::new(pin(500.0), 0.8).unwrap().into(),
        Ucm::new(pin(400.0), 1.3).unwrap().into(),
        PlumbBob::new(pin(500.0), [-0.28, 0.07, 1e-3, -5e-4, 0.01]).unwrap().into(),
        RationalPolynomial::new(pin(500.0), [0.5, -0.1, 1e-3, 1e-3, 0.01, 0.8, 0.05, 0.02]).unwrap().into(),
        Equidistant::new(pin(250.0), [-0.01, 0.02, -0.005, 0.001]).unwrap().into(),
    ]
}

fn image_grid(step: f64) -> Vec<Vector2<f64>> {
    let mut out = Vec::new();
    let mut y = 0.0;
    while y <= H - 1.0 {
        let mut x = 0.0;
        while x <= W - 1.0 {
            out.push(Vector2::new(x, y));
            x += step;
        }
        y += step;
    }
    out.push(Vector2::new(W - 1.0, H - 1.0));
    out
}

#[test]
fn lift_then_project_is_identity_over_the_image() {
    for cam in cameras() {
        for px in image_grid(16.0) {
            let b = cam.lift(&px).unwrap_or_else(|| panic!("{} lift failed at {px:?}", cam.model_name()));
            assert!((b.norm() - 1.0).abs() < 1e-12, "{} bearing not unit", cam.model_name());
            // Scale the bearing: projection must not depend on the depth.
            let back = cam.project(&(b * 3.7)).unwrap();
            // Lift converges to 1e-12 in normalised units, i.e. ~1e-9 px.
            assert!((back - px).norm() < 1e-6, "{} {px:?} -> {back:?}", cam.model_name());
        }
    }
}

#[test]
fn project_then_lift_is_identity_for_points_in_view() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for cam in cameras() {
        let mut n = 0;
        while n < 200 {
            let p = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(0.3..2.0));
            let Some(px) = cam.project(&p) else { continue };
            if !(0.0..W).contains(&px.x) || !(0.0..H).contains(&px.y) {
                continue;
            }
            let b = cam.lift(&px).unwrap();
            assert!((b - p.normalize()).norm() < 1e-9, "{}", cam.model_name());
            n += 1;
        }
    }
}

#[test]
fn analytic_jacobians_match_central_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for cam in cameras() {
        let mut n = 0;
        while n < 50 {
            let px = Vector2::new(rng.random_range(0.0..W), rng.random_range(0.0..H));
            let p = cam.lift(&px).unwrap() * rng.random_range(0.5..3.0);
            let j = cam.project_with_jacobians(&p).unwrap();
            assert!((j.pixel - cam.project(&p).unwrap()).norm() < 1e-12);
            let h = 1e-6 * p.norm();
            for a in 0..3 {
                let mut dp = Vector3::zeros();
                dp[a] = h;
                let num = (cam.project(&(p + dp)).unwrap() - cam.project(&(p - dp)).unwrap()) / (2.0 * h);
                let ana = j.d_point.column(a);
                // Central differences have O(h²) truncation and ~1e-10/h rounding error.
                assert!(
                    (num - ana).norm() < 1e-5 * (1.0 + ana.norm()),
                    "{} d_point[{a}] num {num:?} ana {ana:?}",
                    cam.model_name()
                );
            }
            let params = cam.params();
            assert_eq!(j.d_params.ncols(), params.len());
            for a in 0..params.len() {
                let h = 1e-6 * params[a].abs().max(1e-2);
                let eval = |d: f64| {
                    let mut c = cam;
                    let mut q = params.clone();
                    q[a] += d;
                    c.set_params(&q).unwrap();
                    c.project(&p).unwrap()
                };
                let num = (eval(h) - eval(-h)) / (2.0 * h);
                let ana = j.d_params.column(a);
                assert!(
                    (num - ana).norm() < 1e-5 * (1.0 + ana.norm()),
                    "{} d_params[{}] num {num:?} ana {ana:?}",
                    cam.model_name(),
                    cam.param_names()[a]
                );
            }
            n += 1;
        }
    }
}

#[test]
fn on_axis_jacobians_are_finite() {
    for cam in cameras() {
        let j = cam.project_with_jacobians(&Vector3::new(0.0, 0.0, 2.0)).unwrap();
        assert!(j.d_point.iter().chain(j.d_params.iter()).all(|v| v.is_finite()));
        let c = cam.pinhole();
        assert!((j.pixel - Vector2::new(c.cx, c.cy)).norm() < 1e-12);
    }
}

#[test]
fn known_values() {
    let k = Pinhole::new(500.0, 400.0, 320.0, 240.0).unwrap();
    let p = Vector3::new(1.0, 2.0, 4.0);
    assert_eq!(k.project(&p).unwrap(), Vector2::new(445.0, 440.0));
    // m = (0.25, 0.5), r² = 0.3125.
    let sr = SimpleRadial::new(k, 0.1).unwrap();
    let f = 1.0 + 0.1 * 0.3125;
    assert!((sr.project(&p).unwrap() - Vector2::new(320.0 + 125.0 * f, 240.0 + 200.0 * f)).norm() < 1e-12);
    // plumb_bob, hand expansion at m = (0.25, 0.5).
    let pb = PlumbBob::new(k, [0.1, 0.01, 0.001, 0.002, 0.0001]).unwrap();
    let r2: f64 = 0.3125;
    let rad = 1.0 + 0.1 * r2 + 0.01 * r2 * r2 + 0.0001 * r2.powi(3);
    let xd = 0.25 * rad + 2.0 * 0.001 * 0.125 + 0.002 * (r2 + 0.125);
    let yd = 0.5 * rad + 0.001 * (r2 + 0.5) + 2.0 * 0.002 * 0.125;
    assert!((pb.project(&p).unwrap() - Vector2::new(320.0 + 500.0 * xd, 240.0 + 400.0 * yd)).norm() < 1e-10);
    // Equidistant, 45 degrees off axis with k = 0: r_d = π/4.
    let eq = Equidistant::new(k, [0.0; 4]).unwrap();
    let px = eq.project(&Vector3::new(1.0, 0.0, 1.0)).unwrap();
    assert!((px.x - (320.0 + 500.0 * std::f64::consts::FRAC_PI_4)).abs() < 1e-10);
    // Equidistant images points behind the camera (θ = 135 degrees).
    assert!(eq.project(&Vector3::new(1.0, 0.0, -1.0)).is_some());
    // Division: the ray of m_d = (0.5, 0) is (0.5, 0, 1 + λ/4).
    let dv = Division::new(k, -0.4).unwrap();
    let b = dv.lift(&Vector2::new(570.0, 240.0)).unwrap();
    assert!((b - Vector3::new(0.5, 0.0, 0.9).normalize()).norm() < 1e-12);
    // UCM with ξ = 1 (parabolic-like) maps the 90 degree ray to m_d = x / |X|.
    let uc = Ucm::new(k, 1.0).unwrap();
    assert!((uc.project(&Vector3::new(1.0, 0.0, 0.0)).unwrap().x - 820.0).abs() < 1e-12);
    // Behind the pinhole.
    assert!(k.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
}

#[test]
fn invalid_domain_gives_none_not_panic() {
    let k = pin(500.0);
    let sr = SimpleRadial::new(k, -0.5).unwrap();
    // Beyond the fold radius r² = 1/(3·0.5).
    assert!(sr.project(&Vector3::new(1.0, 0.0, 1.0)).is_none());
    assert!(sr.lift(&Vector2::new(319.5 + 500.0 * 2.0, 241.0)).is_none());
    let dv = Division::new(k, 0.5).unwrap();
    assert!(dv.lift(&Vector2::new(319.5 + 500.0 * 1.5, 241.0)).is_none());
    for cam in cameras() {
        assert!(cam.lift(&Vector2::new(f64::NAN, 1.0)).is_none());
        assert!(cam.project(&Vector3::new(f64::NAN, 0.0, 1.0)).is_none());
        assert!(cam.project(&Vector3::zeros()).is_none());
    }
}

#[test]
fn camera_info_round_trip() {
    for cam in cameras() {
        let parts = cam.to_camera_info_parts(640, 480);
        let back =
            Camera::from_camera_info_parts(&parts.distortion_model, parts.width, parts.height, &parts.k, &parts.d)
                .unwrap();
        if let Camera::Pinhole(_) = cam {
            assert_eq!(back.model_name(), "plumb_bob");
            assert_eq!(back.pinhole(), cam.pinhole());
        } else {
            assert_eq!(back, cam);
        }
    }
}

#[test]
fn camera_info_rejects_bad_input() {
    let k = pin(500.0).k_matrix();
    let e = Camera::from_camera_info_parts("plumb_bob", 640, 480, &k, &[0.1, 0.2]);
    assert!(matches!(e, Err(CameraError::DistortionCount { got: 2, .. })));
    assert!(matches!(Camera::from_camera_info_parts("kannala", 640, 480, &k, &[]), Err(CameraError::UnknownModel(_))));
    assert!(matches!(
        Camera::from_camera_info_parts("plumb_bob", 0, 480, &k, &[0.0; 5]),
        Err(CameraError::BadImageSize { .. })
    ));
    let mut skew = k;
    skew[1] = 3.0;
    assert!(matches!(
        Camera::from_camera_info_parts("plumb_bob", 640, 480, &skew, &[0.0; 5]),
        Err(CameraError::BadK { .. })
    ));
    let mut zero = k;
    zero[0] = 0.0;
    assert!(Camera::from_camera_info_parts("plumb_bob", 640, 480, &zero, &[0.0; 5]).is_err());
    assert!(Camera::from_camera_info_parts("ucm", 640, 480, &k, &[-0.1]).is_err());
    assert!(Camera::from_camera_info_parts("equidistant", 640, 480, &k, &[f64::NAN, 0.0, 0.0, 0.0]).is_err());
    let c = Camera::from_camera_info_parts("rational_polynomial", 640, 480, &k, &[0.1, 0.0, 0.0, 0.0, 0.0]).unwrap();
    assert_eq!(c.params().len(), 12);
    let mut m = c;
    assert!(m.set_params(&[1.0; 3]).is_err());
}

#[test]
fn up_field_is_the_finite_difference_of_projection() {
    let up = up_from_roll_pitch(0.3, -0.4);
    let (r, p) = roll_pitch_from_up(&up);
    assert!((r - 0.3).abs() < 1e-12 && (p + 0.4).abs() < 1e-12);
    for cam in cameras() {
        for px in image_grid(64.0) {
            let Some(s) = field_at(&cam, &px, &up) else { continue };
            let b = cam.lift(&px).unwrap();
            let t = 1e-6;
            let d = (cam.project(&(b + up * t)).unwrap() - cam.project(&(b - up * t)).unwrap()) / (2.0 * t);
            // Central difference, O(t²) error on a direction of unit length.
            assert!((d.normalize() - s.up).norm() < 1e-6, "{} at {px:?}", cam.model_name());
            assert!((s.latitude - b.dot(&up).asin()).abs() < 1e-12);
        }
    }
    // Pinhole, level camera (pitch 0): the up field is uniform (0, -1) and the latitude of the
    // pixel row at the principal point is zero.
    let k = Pinhole::new(500.0, 500.0, 320.0, 240.0).unwrap();
    let s = field_at(&k, &Vector2::new(10.0, 240.0), &up_from_roll_pitch(0.0, 0.0)).unwrap();
    assert!((s.up - Vector2::new(0.0, -1.0)).norm() < 1e-12 && s.latitude.abs() < 1e-12);
}
