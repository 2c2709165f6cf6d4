//! Streaming calibrator: convergence on a moving camera and reset on a zoom change.
#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns
mod common;

use calib_core::camera::{Camera, Pinhole, up_from_roll_pitch};
use calib_perspective::stream::{FrameDecision, StreamConfig, StreamingCalibrator};
use calib_synth::perspective::{FieldGrid, perspective_fields};
use common::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn camera(vfov_deg: f64) -> (Camera, f64) {
    let f = 240.0 / (vfov_deg.to_radians() / 2.0).tan();
    (Pinhole { fx: f, fy: f, cx: 319.5, cy: 239.5 }.into(), f)
}

fn frame(
    cam: &Camera,
    rng: &mut ChaCha8Rng,
    i: usize,
) -> (calib_perspective::FieldObservation, nalgebra::Vector3<f64>) {
    // Pitch sweeps ±30°, roll ±10°: the motion of a robot camera nodding and tilting.
    let pitch = (30.0 * (i as f64 * 0.7).sin()).to_radians();
    let roll = rng.random_range(-10f64..10.0).to_radians();
    let up = up_from_roll_pitch(roll, pitch);
    let f = perspective_fields(
        cam,
        &up,
        &FieldGrid { image_width: IMAGE_W, image_height: IMAGE_H, field_width: 40, field_height: 30 },
        &acceptance_noise(),
        rng,
    );
    let mut o = obs(&f);
    o.stamp_ns = i as i64 * 100_000_000;
    (o, up)
}

#[test]
fn converges_on_a_moving_camera() {
    let (cam, f_true) = camera(60.0);
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let mut s = StreamingCalibrator::new(StreamConfig::default()).unwrap();
    let mut worst_gravity: f64 = 0.0;
    let mut rejected = 0;
    // The drift criterion (< 0.5σ over the last 10 keyframes) needs a few dozen frames.
    for i in 0..90 {
        let (o, up) = frame(&cam, &mut rng, i);
        let r = s.push(&o).unwrap();
        assert!(!matches!(r.decision, FrameDecision::Reset { .. }), "frame {i}: {:?}", r.decision);
        rejected += usize::from(matches!(r.decision, FrameDecision::GateRejected { .. }));
        if let Some(g) = r.gravity_in_camera {
            worst_gravity = worst_gravity.max((-g).dot(&up).clamp(-1.0, 1.0).acos().to_degrees());
        }
    }
    // The gate runs at 99 %: about 0.9 false rejections are expected in 90 frames.
    assert!(rejected <= 3, "{rejected} frames rejected by the gate");
    let p = s.progress();
    // 1° noise, 1200 px per frame: each frame alone gives f to ~0.3 %; 1 % is safe.
    let f = p.focal_px.unwrap();
    assert!((f / f_true - 1.0).abs() < 0.01, "focal {f} vs {f_true}");
    assert!(p.keyframes >= 5 && p.pitch_span_deg >= 20.0, "{p:?}");
    assert!(p.converged, "{}", p.message);
    // Per-frame gravity with fixed intrinsics: single-view accuracy is ~0.05°.
    assert!(worst_gravity < 0.5, "worst per-frame gravity error {worst_gravity}°");
    let rep = s.solve().unwrap();
    assert!((rep.estimate.focal_px.unwrap() / f_true - 1.0).abs() < 0.01);
}

#[test]
fn zoom_change_is_detected_and_resets() {
    let (cam1, _) = camera(60.0);
    let (cam2, f2) = camera(45.0);
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    let mut s = StreamingCalibrator::new(StreamConfig::default()).unwrap();
    for i in 0..12 {
        s.push(&frame(&cam1, &mut rng, i).0).unwrap();
    }
    let mut reset_at = None;
    for i in 12..30 {
        let r = s.push(&frame(&cam2, &mut rng, i).0).unwrap();
        if matches!(r.decision, FrameDecision::Reset { .. }) && reset_at.is_none() {
            reset_at = Some(i);
        }
        if i < 12 + 3 - 1 {
            // A 30 % focal change is far outside the gate: rejected, not absorbed.
            assert!(matches!(r.decision, FrameDecision::GateRejected { .. }), "frame {i}: {:?}", r.decision);
        }
    }
    assert_eq!(reset_at, Some(14), "reset after 3 consecutive rejections");
    assert_eq!(s.progress().resets, 1);
    let f = s.progress().focal_px.unwrap();
    assert!((f / f2 - 1.0).abs() < 0.01, "focal {f} vs {f2} after the zoom");
}
