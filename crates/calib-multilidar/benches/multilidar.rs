//! Benchmarks: end to end for 2 and 3 LiDARs on the synthetic U-turn, and the joint
//! registration alone against points per view and mixture size.
use calib_multilidar::registration::{RegistrationConfig, register};
use calib_multilidar::{Calibrator, Config, ImuMeasurement, Observation, PoseMeasurement, Sweep};
use calib_synth::multilidar::{Scenario, generate};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::{Matrix6, Vector3, Vector6};

fn observations(sc: &Scenario, seed: u64) -> (Vec<Observation>, Vec<nalgebra::Isometry3<f64>>) {
    let data = generate(sc, seed);
    let pn = sc.pose_noise;
    let cov = Matrix6::from_diagonal(&Vector6::new(
        pn.position_m.powi(2),
        pn.position_m.powi(2),
        pn.position_m.powi(2),
        pn.roll_pitch_rad.powi(2),
        pn.roll_pitch_rad.powi(2),
        pn.yaw_rad.powi(2),
    ));
    let mut obs = Vec::new();
    for p in &data.poses {
        obs.push(Observation::Pose(PoseMeasurement {
            time_s: p.time_s,
            world_from_vehicle: p.world_from_vehicle,
            covariance: cov,
        }));
        obs.push(Observation::Imu(ImuMeasurement {
            time_s: p.time_s + 1e-4,
            yaw_rate_rad_s: p.yaw_rate_rad_s,
            yaw_rate_std_rad_s: pn.yaw_rate_rad_s,
            roll_pitch_rad: None,
            attitude_std_rad: 0.0,
        }));
    }
    for s in &data.sweeps {
        obs.push(Observation::Sweep(Sweep {
            sensor: s.sensor,
            time_s: s.time_s,
            points: s.points.clone(),
            point_time_s: None,
        }));
    }
    obs.sort_by(|a, b| a.time_s().total_cmp(&b.time_s()));
    (obs, data.initial_vehicle_from_lidar)
}

fn end_to_end(c: &mut Criterion) {
    let mut g = c.benchmark_group("end_to_end_u_turn");
    g.sample_size(10);
    for (three, rate) in [(false, 2.0), (false, 6.0), (true, 2.0)] {
        let mut sc = Scenario::u_turn(three);
        sc.sweep_rate_hz = rate;
        let (obs, init) = observations(&sc, 1);
        let cfg = Config { initial_vehicle_from_lidar: init, max_sweeps_per_sensor: 200, ..Config::default() };
        let Ok(mut cal) = Calibrator::new(cfg) else {
            eprintln!("bad bench config");
            continue;
        };
        for o in obs {
            let _ = cal.push(o);
        }
        let sweeps: usize = cal.progress().sweeps_per_sensor.iter().sum();
        let id = format!("{}_lidars_{}_sweeps_with_target", if three { 3 } else { 2 }, sweeps);
        let t0 = std::time::Instant::now();
        if let Err(e) = cal.solve() {
            eprintln!("{id}: solve failed: {e}");
            continue;
        }
        // One timed solve is printed even when the criterion benchmark is filtered out.
        eprintln!("{id}: single solve {:.2} s", t0.elapsed().as_secs_f64());
        g.bench_function(BenchmarkId::from_parameter(id), |b| b.iter(|| cal.solve().ok()));
    }
    g.finish();
}

fn registration(c: &mut Criterion) {
    let sc = Scenario::u_turn(false);
    let data = generate(&sc, 2);
    let views: Vec<Vec<Vector3<f64>>> = data
        .sweeps
        .iter()
        .filter(|s| s.points.len() > 200)
        .map(|s| {
            let tf = s.true_world_from_vehicle * data.true_vehicle_from_lidar[s.sensor];
            s.points.iter().map(|p| tf.transform_point(&(*p).into()).coords).collect()
        })
        .collect();
    let mut g = c.benchmark_group("registration");
    g.sample_size(10);
    for pts in [200usize, 800] {
        for spacing in [0.2f64, 0.1] {
            let cfg = RegistrationConfig {
                max_points_per_view: pts,
                centre_spacing_m: spacing,
                iterations_isotropic: 15,
                iterations_refine: 5,
                ..RegistrationConfig::default()
            };
            let k = register(
                &views,
                None,
                &RegistrationConfig { iterations_isotropic: 1, iterations_refine: 0, ..cfg.clone() },
            )
            .map(|r| r.centres.len())
            .unwrap_or(0);
            let id = format!("{}_views_{}_pts_{}_centres", views.len(), pts, k);
            g.bench_function(BenchmarkId::from_parameter(id), |b| b.iter(|| register(&views, None, &cfg).ok()));
        }
    }
    g.finish();
}

criterion_group!(benches, end_to_end, registration);
criterion_main!(benches);
