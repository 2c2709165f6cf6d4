//! Timing breakdown of the whole real-data calibration (SphereCalib example 3, both cameras):
//! image detection and LiDAR detection per scene, the solve, and the whole `Calibrator` run
//! (PNG decoding and file reading outside the timing). Single thread. Medians and minima over
//! the repeats (the minimum is the figure least disturbed by other load on the machine).
//! `cargo run --release -p calib-sphere --example profile_real -- [repeats]`
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stderr, clippy::print_stdout)]
use std::path::Path;
use std::time::Instant;

use calib_sphere::{Calibrator, Image, Observation, PixelFormat, detect_lidar_sphere, detect_sphere};
use rand::SeedableRng;

#[path = "../tests/common/spherecalib.rs"]
mod spherecalib;
use spherecalib::{camera, config};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// CPU time of this thread, ms (Linux schedstat; 0 elsewhere): the figure to compare on a
/// machine shared with other load, where wall time also counts the waits for a core.
fn cpu_ms() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse::<f64>().ok()))
        .unwrap_or(0.0)
        * 1e-6
}

fn min(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::INFINITY, f64::min)
}

fn main() {
    let repeats: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(3);
    let dir = spherecalib::example3(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"));
    let scans: Vec<_> = (1..=spherecalib::SCENES).map(|s| spherecalib::sweep(&dir, s)).collect();
    let full_cfg = config();
    for cam in [1usize, 2] {
        let mut imgs = Vec::new();
        for s in 1..=8usize {
            let img = image::open(spherecalib::image_path(&dir, cam, s)).unwrap().to_rgb8();
            let (w, h) = img.dimensions();
            imgs.push(Image::new(w as usize, h as usize, PixelFormat::Rgb8, img.into_raw()).unwrap());
        }
        let k = camera(cam);
        let mut img_t = vec![Vec::new(); 8];
        let mut lid_t = vec![Vec::new(); 8];
        let mut whole = Vec::new();
        for _ in 0..repeats {
            for s in 0..8 {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
                let t0 = Instant::now();
                let ok = detect_sphere(&imgs[s], &k, &full_cfg.detector, &mut rng).is_ok();
                img_t[s].push(t0.elapsed().as_secs_f64() * 1e3);
                assert!(ok, "C{cam} scene {}", s + 1);
                let t0 = Instant::now();
                let r = detect_lidar_sphere(std::slice::from_ref(&scans[s]), &full_cfg.lidar, &mut rng);
                lid_t[s].push(t0.elapsed().as_secs_f64() * 1e3);
                if let Err(e) = r {
                    println!("C{cam} scan {}: {e}", s + 1);
                }
            }
            let t0 = Instant::now();
            let c0 = cpu_ms();
            let mut cal = Calibrator::new(config(), k).unwrap();
            for (s, (img, sw)) in imgs.iter().zip(&scans).enumerate() {
                let _ =
                    cal.push(Observation::Scene { stamp_s: s as f64, image: img.clone(), sweeps: vec![sw.clone()] });
            }
            let t1 = Instant::now();
            let rep = cal.solve().unwrap();
            let solve_ms = t1.elapsed().as_secs_f64() * 1e3;
            whole.push((t0.elapsed().as_secs_f64() * 1e3, solve_ms, rep.reprojection_rms_px, rep.used, cpu_ms() - c0));
        }
        let im_min: f64 = img_t.iter().map(|v| min(v)).sum();
        let li_min: f64 = lid_t.iter().map(|v| min(v)).sum();
        let whole_min = min(&whole.iter().map(|x| x.0).collect::<Vec<_>>());
        println!(
            "C{cam} minimum over {repeats} repeats: image sum {im_min:.0} ms, lidar sum {li_min:.0} ms, whole {whole_min:.0} ms"
        );
        let im: Vec<f64> = img_t.into_iter().map(median).collect();
        let li: Vec<f64> = lid_t.into_iter().map(median).collect();
        println!("C{cam} image detection per scene (ms): {:.0?}, sum {:.0}", im, im.iter().sum::<f64>());
        println!("C{cam} lidar detection per scene (ms): {:.0?}, sum {:.0}", li, li.iter().sum::<f64>());
        let w = median(whole.iter().map(|x| x.0).collect());
        let s = median(whole.iter().map(|x| x.1).collect());
        let cpu = median(whole.iter().map(|x| x.4).collect());
        println!("C{cam} whole calibration CPU time (median): {cpu:.0} ms");
        println!(
            "C{cam} whole calibration (8 scenes + solve): {w:.0} ms (solve {s:.1} ms); RMS {:.2} px, used {}",
            whole[0].2, whole[0].3
        );
    }
}
