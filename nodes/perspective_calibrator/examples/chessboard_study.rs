//! Per-view classical extraction on OpenCV's chessboard sample (left camera): focal length,
//! distortion and the chosen vertical of each view against the board axes of OpenCV's
//! calibration (`scripts/perspective/chessboard_reference.json`).
//!
//! `cargo run --profile test -p perspective_calibrator --example chessboard_study -- [model] [side]`
#![allow(clippy::unwrap_used, clippy::expect_used)] // study binary on fixed data: abort loudly
use calib_convert::image::{PixelFormat, compressed_to};
use calib_msgs::sensor_msgs::CompressedImage;
use calib_perspective::FieldModel;
use calib_perspective::classical::{ClassicalConfig, GrayImage, extract_fields};
use rand::SeedableRng;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/opencv_chessboard_stereo");

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let model = match a.get(1).map(String::as_str) {
        Some("division") => FieldModel::Division,
        Some("simple_radial") => FieldModel::SimpleRadial,
        _ => FieldModel::Pinhole,
    };
    let side = a.get(2).cloned().unwrap_or_else(|| "left".into());
    let mut files: Vec<_> = std::fs::read_dir(DATA)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with(&side))
        .collect();
    files.sort();
    let cfg =
        ClassicalConfig { model, estimate_distortion: model != FieldModel::Pinhole, ..ClassicalConfig::default() };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    for f in files {
        let msg = CompressedImage { format: "jpeg".into(), data: std::fs::read(&f).unwrap(), ..Default::default() };
        let px = compressed_to(&msg, PixelFormat::Gray8).unwrap();
        let img = GrayImage::from_u8(px.width as usize, px.height as usize, &px.data).unwrap();
        let t = std::time::Instant::now();
        let r = extract_fields(&img, &cfg, &mut rng);
        let ms = t.elapsed().as_secs_f64() * 1e3;
        let name = f.file_name().unwrap().to_string_lossy().to_string();
        match r {
            Ok(o) => println!(
                "{name}: {} segs, axes {:?}, rms {:.2} px, f {:.1} (rel sigma {:.4}) (own {}), k {:.3}, up {:?}, {ms:.0} ms",
                o.segments.len(),
                o.axis_segments,
                o.rms_px,
                o.focal_px.unwrap_or(f64::NAN),
                o.focal_rel_sigma,
                o.focal_from_frame,
                o.distortion,
                o.up_in_camera.map(|u| [
                    (u.x * 1e3).round() / 1e3,
                    (u.y * 1e3).round() / 1e3,
                    (u.z * 1e3).round() / 1e3
                ]),
            ),
            Err(e) => println!("{name}: {e}"),
        }
    }
}
