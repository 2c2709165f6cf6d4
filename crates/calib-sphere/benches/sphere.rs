//! Benchmarks: image detection at 1280x1024, LiDAR centre for a ~20k-point scan, final solve
//! for 10 and 50 scenes, 400 accumulated sweeps, and the whole real-data calibration (SphereCalib
//! example 3, C1). `cargo bench -p calib-sphere --bench sphere`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test / bench code: panics are failures
use calib_core::camera::Pinhole;
use calib_sphere::{
    CenterPair, DetectorConfig, ExtrinsicConfig, Image, LidarConfig, PixelFormat, Sweep, detect_lidar_sphere,
    detect_sphere, solve_extrinsic,
};
use calib_synth::sphere::{
    Ball, BeamModel, ImageRenderConfig, LidarErrorModel, LidarSensor, LidarWorld, default_camera_from_lidar,
    render_balls, scene_centres, to_lidar,
};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

#[path = "../tests/common/spherecalib.rs"]
mod spherecalib;

fn image_detection(c: &mut Criterion) {
    let cam = Pinhole::new(1000.0, 1000.0, 640.0, 512.0).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let cfg = ImageRenderConfig { width: 1280, height: 1024, ..ImageRenderConfig::default() };
    let ball = Ball { center_cam: Vector3::new(0.3, -0.2, 2.0), radius_m: 0.1, rgb: [230, 120, 30] };
    let r = render_balls(&cam, &[ball], &cfg, &mut rng);
    let img = Image::new(r.width, r.height, PixelFormat::Rgb8, r.rgb).unwrap();
    let colour = DetectorConfig { target_hue_deg: Some(27.0), ..DetectorConfig::default() };
    let edges = DetectorConfig::default();
    let mut g = c.benchmark_group("image_1280x1024");
    g.sample_size(10);
    g.bench_function("colour_route", |b| b.iter(|| detect_sphere(&img, &cam, &colour, &mut rng).is_ok()));
    g.bench_function("edge_route", |b| b.iter(|| detect_sphere(&img, &cam, &edges, &mut rng).is_ok()));
    g.finish();
}

fn lidar_centre(c: &mut Criterion) {
    // One full 32-beam sweep limited to a 120-degree front sector (~11k points) plus a
    // second sweep: ~20k points with ground, walls and the ball.
    let sensor = LidarSensor::new(BeamModel::spinning(32), LidarErrorModel::realistic(0.015), 3);
    let center = Vector3::new(2.5, 0.3, -0.2);
    let mut world = LidarWorld::ball(center, 0.1, Some(1.2));
    world.planes.push((Vector3::new(1.0, 0.0, 0.0), 6.0));
    world.planes.push((Vector3::new(0.0, 1.0, 0.0), 4.0));
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let sweeps: Vec<Sweep> = (0..2)
        .map(|k| {
            let s = sensor.sweep(&world, k, Some((0.0, 60f64.to_radians())), &mut rng);
            Sweep { points: s.points, ray_ids: Some(s.ray_ids) }
        })
        .collect();
    let n: usize = sweeps.iter().map(|s| s.points.len()).sum();
    eprintln!("lidar scan points: {n}");
    let cfg = LidarConfig::default();
    c.bench_function("lidar_centre_scan", |b| b.iter(|| detect_lidar_sphere(&sweeps, &cfg, &mut rng).is_ok()));
    // A static scene accumulated over 400 sweeps (40 s at 10 Hz) of the same sector: per-ray
    // medians first (ray ids), then the same pipeline.
    let acc: Vec<Sweep> = (0..400)
        .map(|k| {
            let s = sensor.sweep(&world, k, Some((0.0, 60f64.to_radians())), &mut rng);
            Sweep { points: s.points, ray_ids: Some(s.ray_ids) }
        })
        .collect();
    let n: usize = acc.iter().map(|s| s.points.len()).sum();
    eprintln!("accumulated points: {n}");
    let mut g = c.benchmark_group("lidar_centre_accumulated");
    g.sample_size(10);
    g.bench_function("sweeps_400", |b| b.iter(|| detect_lidar_sphere(&acc, &cfg, &mut rng).is_ok()));
    g.finish();
}

/// The whole real-data calibration: SphereCalib example 3, camera C1, 8 scenes (PNG decoding
/// and file reading outside the timing): detection in both sensors, collection, solve with
/// leave-one-out.
fn real_data(c: &mut Criterion) {
    use calib_sphere::{Calibrator, Observation};
    let dir = spherecalib::example3(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"));
    if !dir.exists() {
        eprintln!("real data missing at {}: skipping the real-data bench", dir.display());
        return;
    }
    let scenes: Vec<(Image, Sweep)> = (1..=spherecalib::SCENES)
        .map(|s| {
            let img = image::open(spherecalib::image_path(&dir, 1, s)).unwrap().to_rgb8();
            let (w, h) = img.dimensions();
            let img = Image::new(w as usize, h as usize, PixelFormat::Rgb8, img.into_raw()).unwrap();
            (img, spherecalib::sweep(&dir, s))
        })
        .collect();
    let cam = spherecalib::camera(1);
    let cfg = spherecalib::config();
    let mut g = c.benchmark_group("real_spherecalib_c1");
    g.sample_size(10);
    g.bench_function("eight_scenes_and_solve", |b| {
        b.iter(|| {
            let mut cal = Calibrator::new(cfg.clone(), cam).unwrap();
            for (k, (img, sw)) in scenes.iter().enumerate() {
                let _ =
                    cal.push(Observation::Scene { stamp_s: k as f64, image: img.clone(), sweeps: vec![sw.clone()] });
            }
            cal.solve().is_ok()
        })
    });
    g.bench_function("one_image_detection", |b| {
        b.iter(|| detect_sphere(&scenes[0].0, &cam, &cfg.detector, &mut ChaCha8Rng::seed_from_u64(1)).is_ok())
    });
    g.finish();
}

fn pairs(n: usize) -> Vec<CenterPair> {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let t = default_camera_from_lidar();
    let cam = Pinhole::new(900.0, 900.0, 640.0, 360.0).unwrap();
    scene_centres(n, (1.2, 3.0), 28.0, 0.6, &mut rng)
        .into_iter()
        .map(|c| {
            let mut g = || -> f64 { StandardNormal.sample(&mut rng) };
            let m = Vector2::new(c.x / c.z + g() * 3e-4, c.y / c.z + g() * 3e-4);
            CenterPair {
                lidar_m: to_lidar(&t, &c) + Vector3::new(g(), g(), g()) * 0.005,
                lidar_cov: Matrix3::identity() * 2.5e-5,
                image_normalised: m,
                image_normalised_cov: Matrix2::identity() * 9e-8,
                image_px: cam.to_pixel(&m),
                camera_m: c,
            }
        })
        .collect()
}

fn final_solve(c: &mut Criterion) {
    let cam = Pinhole::new(900.0, 900.0, 640.0, 360.0).unwrap();
    let cfg = ExtrinsicConfig::default();
    let mut g = c.benchmark_group("final_solve");
    for n in [10usize, 50] {
        let p = pairs(n);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        g.bench_function(format!("scenes_{n}"), |b| b.iter(|| solve_extrinsic(&p, &cam, &cfg, &mut rng).is_ok()));
    }
    g.finish();
}

criterion_group!(benches, image_detection, lidar_centre, final_solve, real_data);
criterion_main!(benches);
