//! Weak single views: rendered corridor views at any yaw (the rendered tests and bags keep the
//! corridor within +-43 degrees of its axis), classical extraction and a one-view solve, with
//! every frame's focal length, gravity error and reported standard deviations. Views that look
//! at a side wall show few segments and often only two Manhattan axes; the study lists the
//! frames whose gravity is off by more than 1 degree, with what the extractor and the solver
//! claimed about them (a `None` std is the solver's "not observable"), and counts the frames
//! whose gravity or focal length is off by more than 3 reported sigma (confidently wrong).
//!
//! `cargo run --release -p calib-perspective --example corridor_weak_views -- [scenes] [max_pitch_deg]`
//! (with `DUMP_DIR=dir`, each frame off by more than 1 degree is written there as PGM, with its
//! segments and vanishing points as text)
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)] // study binary
use calib_core::camera::{Camera, Pinhole};
use calib_perspective::classical::{ClassicalConfig, GrayImage, extract_fields};
use calib_perspective::{Calibrator, Config};
use calib_synth::perspective::{SceneKind, any_yaw_views};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let scenes: u64 = a.get(1).map_or(20, |s| s.parse().unwrap());
    let max_pitch: f64 = a.get(2).map_or(25.0, |s| s.parse().unwrap());
    let f = 240.0 / 30f64.to_radians().tan();
    let cam: Camera = Pinhole { fx: f, fy: f, cx: 319.5, cy: 239.5 }.into();
    let (mut off, mut off_confident, mut frames, mut f_confident, mut competing) = (0, 0, 0, 0, 0);
    for (seed, v) in any_yaw_views(SceneKind::Corridor, 0..scenes, 4, &cam, 15f64.to_radians(), max_pitch.to_radians())
    {
        let (yaw, roll, pitch, truth) = (v.yaw, v.roll, v.pitch, v.up_in_camera);
        let img = GrayImage::from_u8(640, 480, &v.image).unwrap();
        let Ok(o) = extract_fields(&img, &ClassicalConfig::default(), &mut ChaCha8Rng::seed_from_u64(7)) else {
            continue;
        };
        let Some(u) = o.up_in_camera else { continue };
        frames += 1;
        let g = u.dot(&truth).clamp(-1.0, 1.0).acos().to_degrees();
        let mut cal = Calibrator::new(Config::default()).unwrap();
        cal.push(&o.observation).unwrap();
        competing += usize::from(o.up_ambiguity_rad > 0.0);
        let (gs, std_deg, f_err) = match cal.solve() {
            Ok(rep) => (
                rep.estimate.views[0].up_in_camera.dot(&truth).clamp(-1.0, 1.0).acos().to_degrees(),
                rep.uncertainty.as_ref().map(|s| s.views[0].gravity_rad.to_degrees()),
                match (rep.estimate.focal_px, rep.uncertainty.as_ref()) {
                    (Some(fe), Some(u)) => Some(((fe / f).ln().abs(), u.focal_px / fe)),
                    _ => None,
                },
            ),
            Err(_) => (f64::NAN, None, None),
        };
        if let Some((e, s)) = f_err
            && e > 3.0 * s
        {
            f_confident += 1;
            println!(
                "scene {seed}: focal {:+.1} % with a reported {:.1} % ({} segments, gravity {gs:.2} deg)",
                e * 100.0,
                s * 100.0,
                o.segments.len()
            );
        }
        if g > 1.0 {
            if let Some(dir) = std::env::var_os("DUMP_DIR") {
                // The frame as PGM and its segments and vanishing points as text.
                let base = std::path::Path::new(&dir).join(format!("scene{seed}_frame{frames}"));
                let mut pgm = b"P5\n640 480\n255\n".to_vec();
                pgm.extend(img.data.iter().map(|&v| v as u8));
                std::fs::write(base.with_extension("pgm"), pgm).unwrap();
                let mut t = String::new();
                for v in std::iter::once(&o.vertical_vp).chain(&o.horizontal_vps) {
                    t += &format!("vp {} {} {}\n", v.x, v.y, v.z);
                }
                for sg in &o.segments {
                    t += &format!("seg {} {} {} {}\n", sg.p0.x, sg.p0.y, sg.p1.x, sg.p1.y);
                }
                std::fs::write(base.with_extension("txt"), t).unwrap();
            }
            off += 1;
            if std_deg.is_some_and(|s| g > 3.0 * s) {
                off_confident += 1;
            }
            println!(
                "scene {seed} yaw {:6.1} roll {:5.1} pitch {:5.1}: {} segments, per axis {:?}, f {:7.1} px ({:+.1} %, rel sigma {:.3}, own {}), rms {:.2} px; gravity error extractor {g:.2} deg, solver {gs:.2} deg, solver std {}",
                yaw.to_degrees(),
                roll.to_degrees(),
                pitch.to_degrees(),
                o.segments.len(),
                o.axis_segments,
                o.focal_px.unwrap_or(f64::NAN),
                (o.focal_px.unwrap_or(f64::NAN) / f - 1.0) * 100.0,
                o.focal_rel_sigma,
                o.focal_from_frame,
                o.rms_px,
                std_deg.map_or("none (not observable)".to_string(), |s| format!("{s:.2} deg")),
            );
        }
    }
    println!("{off} of {frames} frames off by more than 1 degree, {off_confident} of them beyond 3 reported sigma");
    println!("{f_confident} of {frames} frames with a focal length beyond 3 reported sigma");
    println!("{competing} of {frames} frames with readings competing for the vertical");
}
