//! Multi-LiDAR scenes: ray-cast LiDARs on a vehicle driving a U-turn, an S-curve or a straight
//! line past an asymmetric box target on a ground plane (spec `multilidar.md` B.8), with noisy
//! pose sources, initial extrinsic errors and the ground truth.
//!
//! Frames: world x east, y north, z up, ground at z = 0; vehicle REP-103 (x forward, y left,
//! z up) with its origin on the ground; `world_from_vehicle`, `vehicle_from_lidar`.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, StandardNormal};

/// Axis-aligned box (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// Lower corner.
    pub min: Vector3<f64>,
    /// Upper corner.
    pub max: Vector3<f64>,
}

/// Ground plane z = 0 plus boxes standing on it, the whole target turned by `yaw_rad` about
/// the vertical through `pivot`.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Boxes (in the target's own axes, placed at `pivot`).
    pub boxes: Vec<Aabb>,
    /// Rotation of the target about the vertical (rad).
    pub yaw_rad: f64,
    /// Pivot of that rotation (world).
    pub pivot: Vector3<f64>,
}

impl Scene {
    /// The spec's asymmetric target (main body 1.2 x 0.8 x 1.0 m, an offset 0.6 x 0.4 x 0.6 m top
    /// block and a 0.3 x 0.3 x 0.5 m side block) with its base centre at `c`.
    pub fn asymmetric_target(c: Vector3<f64>) -> Self {
        let b = |lo: [f64; 3], hi: [f64; 3]| Aabb { min: c + Vector3::from(lo), max: c + Vector3::from(hi) };
        Self {
            boxes: vec![
                b([-0.6, -0.4, 0.0], [0.6, 0.4, 1.0]),
                b([-0.6, 0.0, 1.0], [0.0, 0.4, 1.6]),
                b([0.6, -0.4, 0.0], [0.9, -0.1, 0.5]),
            ],
            yaw_rad: 0.0,
            pivot: c,
        }
    }

    /// The same target turned by `yaw_rad` about its base centre. At 45 degrees two of its
    /// vertical faces are seen from every direction within 90 degrees of the diagonal, so
    /// sensors that view it from different sides still share surfaces.
    pub fn turned(mut self, yaw_rad: f64) -> Self {
        self.yaw_rad = yaw_rad;
        self
    }

    /// Distance along the unit ray `o + r d` to the first hit (boxes or ground), if any.
    pub fn raycast(&self, o_world: &Vector3<f64>, d_world: &Vector3<f64>) -> Option<f64> {
        let mut best = f64::INFINITY;
        // Boxes are axis-aligned in the target's frame: turn the ray into it.
        let inv = UnitQuaternion::from_euler_angles(0.0, 0.0, -self.yaw_rad);
        let o = &(inv * (o_world - self.pivot) + self.pivot);
        let d = &(inv * d_world);
        for b in &self.boxes {
            let mut tn = f64::NEG_INFINITY;
            let mut tf = f64::INFINITY;
            let mut ok = true;
            for a in 0..3 {
                if d[a].abs() < 1e-15 {
                    if o[a] < b.min[a] || o[a] > b.max[a] {
                        ok = false;
                        break;
                    }
                    continue;
                }
                let t1 = (b.min[a] - o[a]) / d[a];
                let t2 = (b.max[a] - o[a]) / d[a];
                tn = tn.max(t1.min(t2));
                tf = tf.min(t1.max(t2));
            }
            if ok && tn <= tf && tn > 0.0 && tn < best {
                best = tn;
            }
        }
        if d_world.z < -1e-12 {
            let tg = -o_world.z / d_world.z;
            if tg > 0.0 && tg < best {
                best = tg;
            }
        }
        best.is_finite().then_some(best)
    }

    /// Centre of the boxes' joint bounding box (world).
    pub fn target_centre(&self) -> Vector3<f64> {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for b in &self.boxes {
            lo = lo.inf(&b.min);
            hi = hi.sup(&b.max);
        }
        let c = (lo + hi) / 2.0;
        UnitQuaternion::from_euler_angles(0.0, 0.0, self.yaw_rad) * (c - self.pivot) + self.pivot
    }
}

/// A ray-casting LiDAR.
#[derive(Debug, Clone, PartialEq)]
pub struct LidarModel {
    /// Horizontal field of view, half width (rad), centred on the sensor x axis.
    pub azimuth_half_fov_rad: f64,
    /// Azimuth step (rad).
    pub azimuth_step_rad: f64,
    /// Number of beams (rows).
    pub beams: usize,
    /// Vertical field of view, half width (rad).
    pub elevation_half_fov_rad: f64,
    /// Range noise standard deviation (m).
    pub range_noise_m: f64,
    /// Minimum range (m).
    pub min_range_m: f64,
    /// Maximum range (m).
    pub max_range_m: f64,
    /// Only cast rays within this angle of the target centre (rad), for speed; `None`: all.
    pub target_window_rad: Option<f64>,
}

impl Default for LidarModel {
    /// 120 x 25 degrees like the CaLiV sample, on a 0.1 x 0.25 degree grid (the sample has
    /// 0.18 x 0.166; a 0.2 x 0.5 grid leaves too few points on a 1.5 m target at 20 m).
    fn default() -> Self {
        Self {
            azimuth_half_fov_rad: 60f64.to_radians(),
            azimuth_step_rad: 0.1f64.to_radians(),
            beams: 101,
            elevation_half_fov_rad: 12.5f64.to_radians(),
            range_noise_m: 0.02,
            min_range_m: 1.0,
            max_range_m: 80.0,
            target_window_rad: Some(8f64.to_radians()),
        }
    }
}

impl LidarModel {
    /// Unit ray directions in the sensor frame.
    pub fn directions(&self) -> Vec<Vector3<f64>> {
        let naz = (2.0 * self.azimuth_half_fov_rad / self.azimuth_step_rad).floor() as usize;
        let mut out = Vec::with_capacity(naz * self.beams);
        for b in 0..self.beams {
            let el = if self.beams > 1 {
                -self.elevation_half_fov_rad + 2.0 * self.elevation_half_fov_rad * b as f64 / (self.beams - 1) as f64
            } else {
                0.0
            };
            for i in 0..naz {
                let az = -self.azimuth_half_fov_rad + (i as f64 + 0.5) * self.azimuth_step_rad;
                out.push(Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()));
            }
        }
        out
    }
}

/// Path of the vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Path {
    /// Straight approach along +x ending at the origin, a right-hand half circle of
    /// `radius_m` about (0, -radius), a straight exit along -x.
    UTurn {
        /// Turn radius (m).
        radius_m: f64,
        /// Length of the approach and of the exit (m).
        straight_m: f64,
    },
    /// Straight, a left arc, a right arc of the same angle, straight.
    SCurve {
        /// Arc radius (m).
        radius_m: f64,
        /// Angle of each arc (rad).
        arc_rad: f64,
        /// Length of the straights (m).
        straight_m: f64,
    },
    /// Straight along +x from `(start_x_m, 0)`.
    Straight {
        /// Start x (m).
        start_x_m: f64,
        /// Length (m).
        length_m: f64,
    },
}

/// Truth trajectory: a path driven at constant speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drive {
    /// Path.
    pub path: Path,
    /// Speed (m/s).
    pub speed_m_s: f64,
}

impl Drive {
    /// Total length (m).
    pub fn length_m(&self) -> f64 {
        match self.path {
            Path::UTurn { radius_m, straight_m } => 2.0 * straight_m + std::f64::consts::PI * radius_m,
            Path::SCurve { radius_m, arc_rad, straight_m } => 2.0 * straight_m + 2.0 * arc_rad * radius_m,
            Path::Straight { length_m, .. } => length_m,
        }
    }

    /// Duration (s).
    pub fn duration_s(&self) -> f64 {
        self.length_m() / self.speed_m_s
    }

    /// Planar state at arc length `s`: (x, y, yaw, curvature).
    fn planar(&self, s: f64) -> (f64, f64, f64, f64) {
        match self.path {
            Path::UTurn { radius_m: r, straight_m: l } => {
                if s < l {
                    (s - l, 0.0, 0.0, 0.0)
                } else if s < l + std::f64::consts::PI * r {
                    let phi = (s - l) / r;
                    (r * phi.sin(), -r + r * phi.cos(), -phi, -1.0 / r)
                } else {
                    let e = s - l - std::f64::consts::PI * r;
                    (-e, -2.0 * r, -std::f64::consts::PI, 0.0)
                }
            }
            Path::SCurve { radius_m: r, arc_rad: a, straight_m: l } => {
                if s < l {
                    return (s - l, 0.0, 0.0, 0.0);
                }
                // End of the left arc (centre (0, r)).
                let (x1, y1) = (r * a.sin(), r - r * a.cos());
                if s < l + a * r {
                    let phi = (s - l) / r;
                    return (r * phi.sin(), r - r * phi.cos(), phi, 1.0 / r);
                }
                // Right arc: centre on the right of the heading a.
                let (cx, cy) = (x1 + r * a.sin(), y1 - r * a.cos());
                if s < l + 2.0 * a * r {
                    let phi = a - (s - l - a * r) / r;
                    return (cx - r * phi.sin(), cy + r * phi.cos(), phi, -1.0 / r);
                }
                let e = s - l - 2.0 * a * r;
                let (x2, y2) = (cx, cy + r);
                (x2 + e, y2, 0.0, 0.0)
            }
            Path::Straight { start_x_m, .. } => (start_x_m + s, 0.0, 0.0, 0.0),
        }
    }

    /// True `world_from_vehicle` at time `t` (s), clamped to the path.
    pub fn world_from_vehicle(&self, t: f64) -> Isometry3<f64> {
        let s = (t * self.speed_m_s).clamp(0.0, self.length_m());
        let (x, y, yaw, _) = self.planar(s);
        Isometry3::from_parts(Translation3::new(x, y, 0.0), UnitQuaternion::from_euler_angles(0.0, 0.0, yaw))
    }

    /// True yaw rate (rad/s).
    pub fn yaw_rate(&self, t: f64) -> f64 {
        let s = (t * self.speed_m_s).clamp(0.0, self.length_m());
        self.planar(s).3 * self.speed_m_s
    }
}

/// Noise of the simulated pose sources (white, per sample).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseNoise {
    /// Position (m).
    pub position_m: f64,
    /// Roll and pitch (rad).
    pub roll_pitch_rad: f64,
    /// Yaw (rad).
    pub yaw_rad: f64,
    /// IMU yaw rate (rad/s).
    pub yaw_rate_rad_s: f64,
    /// Wheel speed (m/s).
    pub speed_m_s: f64,
}

impl Default for PoseNoise {
    /// The spec's "UKF output" level: 1 cm, 0.02 deg roll/pitch, 0.05 deg yaw.
    fn default() -> Self {
        Self {
            position_m: 0.01,
            roll_pitch_rad: 0.02f64.to_radians(),
            yaw_rad: 0.05f64.to_radians(),
            yaw_rate_rad_s: 0.005,
            speed_m_s: 0.05,
        }
    }
}

/// A complete multi-LiDAR scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// World.
    pub scene: Scene,
    /// Truth trajectory.
    pub drive: Drive,
    /// True `vehicle_from_lidar` per sensor.
    pub vehicle_from_lidar: Vec<Isometry3<f64>>,
    /// LiDAR model (all sensors).
    pub lidar: LidarModel,
    /// Sweep rate per sensor (Hz).
    pub sweep_rate_hz: f64,
    /// Pose / odometry rate (Hz).
    pub pose_rate_hz: f64,
    /// Pose noise.
    pub pose_noise: PoseNoise,
    /// Initial extrinsic error: uniform in +- this per rotation axis (rad).
    pub initial_rotation_error_rad: f64,
    /// Initial extrinsic error: uniform in +- this per translation axis (m).
    pub initial_translation_error_m: f64,
}

/// Yaw of the scenario targets (rad): turned so that sensors viewing it from the west-north-west
/// and the west-south-west share two vertical faces (an axis-aligned target shows them disjoint
/// faces, and views of disjoint faces cannot be registered to each other).
pub const TARGET_YAW_RAD: f64 = std::f64::consts::FRAC_PI_4;

/// The front/rear rig of the CaLiV sample (10 deg down-pitch); with `three`, a left sensor.
pub fn calib_rig(three: bool) -> Vec<Isometry3<f64>> {
    let t = |rpy: [f64; 3], p: [f64; 3]| {
        Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            UnitQuaternion::from_euler_angles(rpy[0].to_radians(), rpy[1].to_radians(), rpy[2].to_radians()),
        )
    };
    let mut v = vec![t([0.0, 10.0, 0.0], [2.259, 0.0, 1.938]), t([0.0, 10.0, 180.0], [-0.399, 0.003, 2.098])];
    if three {
        v.push(t([0.0, 8.0, 90.0], [0.9, 0.85, 1.85]));
    }
    v
}

impl Scenario {
    /// The spec's U-turn (radius 9.1 m, 10 m straights, 1.5 m/s) past the target at (15, -9).
    pub fn u_turn(three_sensors: bool) -> Self {
        Self {
            scene: Scene::asymmetric_target(Vector3::new(15.0, -9.0, 0.0)).turned(TARGET_YAW_RAD),
            drive: Drive { path: Path::UTurn { radius_m: 9.1, straight_m: 10.0 }, speed_m_s: 1.5 },
            vehicle_from_lidar: calib_rig(three_sensors),
            lidar: LidarModel::default(),
            sweep_rate_hz: 2.0,
            pose_rate_hz: 20.0,
            pose_noise: PoseNoise::default(),
            initial_rotation_error_rad: 3f64.to_radians(),
            initial_translation_error_m: 0.2,
        }
    }

    /// An S-curve (two 60 deg arcs of 12 m radius) past the target.
    pub fn s_curve(three_sensors: bool) -> Self {
        Self {
            drive: Drive {
                path: Path::SCurve { radius_m: 12.0, arc_rad: 60f64.to_radians(), straight_m: 8.0 },
                speed_m_s: 1.5,
            },
            scene: Scene::asymmetric_target(Vector3::new(12.0, -6.0, 0.0)).turned(TARGET_YAW_RAD),
            ..Self::u_turn(three_sensors)
        }
    }

    /// A straight pass along x, target 9 m to the right (the negative control).
    pub fn straight(three_sensors: bool) -> Self {
        Self {
            drive: Drive { path: Path::Straight { start_x_m: -5.0, length_m: 40.0 }, speed_m_s: 1.5 },
            ..Self::u_turn(three_sensors)
        }
    }
}

/// One simulated sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSweep {
    /// Sensor index.
    pub sensor: usize,
    /// Time (s).
    pub time_s: f64,
    /// Points in the sensor frame (m).
    pub points: Vec<Vector3<f64>>,
    /// True `world_from_vehicle` at the sweep.
    pub true_world_from_vehicle: Isometry3<f64>,
}

/// One simulated pose / odometry sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimPose {
    /// Time (s).
    pub time_s: f64,
    /// Noisy `world_from_vehicle` (localiser).
    pub world_from_vehicle: Isometry3<f64>,
    /// True pose.
    pub true_world_from_vehicle: Isometry3<f64>,
    /// Noisy yaw rate (rad/s).
    pub yaw_rate_rad_s: f64,
    /// Noisy forward speed (m/s).
    pub speed_m_s: f64,
}

/// Generated data with ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct Data {
    /// Sweeps of all sensors, in time order.
    pub sweeps: Vec<SimSweep>,
    /// Pose samples in time order.
    pub poses: Vec<SimPose>,
    /// True `vehicle_from_lidar`.
    pub true_vehicle_from_lidar: Vec<Isometry3<f64>>,
    /// Initial (perturbed) `vehicle_from_lidar`.
    pub initial_vehicle_from_lidar: Vec<Isometry3<f64>>,
}

/// Simulates one sweep of a sensor at `world_from_lidar`, points in the sensor frame.
pub fn scan<R: Rng>(
    scene: &Scene,
    lidar: &LidarModel,
    dirs: &[Vector3<f64>],
    world_from_lidar: &Isometry3<f64>,
    rng: &mut R,
) -> Vec<Vector3<f64>> {
    let o = world_from_lidar.translation.vector;
    let rot = world_from_lidar.rotation;
    let aim = (scene.target_centre() - o).normalize();
    let cos_win = lidar.target_window_rad.map(f64::cos);
    let mut out = Vec::new();
    for d in dirs {
        let dw = rot * d;
        if let Some(c) = cos_win
            && dw.dot(&aim) < c
        {
            continue;
        }
        let Some(r) = scene.raycast(&o, &dw) else { continue };
        if r < lidar.min_range_m || r > lidar.max_range_m {
            continue;
        }
        let n: f64 = StandardNormal.sample(rng);
        out.push(d * (r + lidar.range_noise_m * n));
    }
    out
}

fn perturb<R: Rng>(t: &Isometry3<f64>, rot: f64, trans: f64, rng: &mut R) -> Isometry3<f64> {
    let mut u = |b: f64| if b > 0.0 { rng.random_range(-b..b) } else { 0.0 };
    let w = Vector3::new(u(rot), u(rot), u(rot));
    let d = Vector3::new(u(trans), u(trans), u(trans));
    Isometry3::from_parts(
        Translation3::from(t.translation.vector + d),
        UnitQuaternion::from_scaled_axis(w) * t.rotation,
    )
}

/// Generates the data of a scenario (deterministic in `seed`).
pub fn generate(sc: &Scenario, seed: u64) -> Data {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let initial: Vec<Isometry3<f64>> = sc
        .vehicle_from_lidar
        .iter()
        .map(|t| perturb(t, sc.initial_rotation_error_rad, sc.initial_translation_error_m, &mut rng))
        .collect();
    let dur = sc.drive.duration_s();
    let nz = |s: f64, rng: &mut ChaCha8Rng| -> f64 {
        if s > 0.0 { Normal::new(0.0, s).map_or(0.0, |n| n.sample(rng)) } else { 0.0 }
    };
    let pn = sc.pose_noise;
    let mut poses = Vec::new();
    let np = (dur * sc.pose_rate_hz).floor() as usize;
    for k in 0..=np {
        let t = k as f64 / sc.pose_rate_hz;
        let truth = sc.drive.world_from_vehicle(t);
        let (r, p, y) = truth.rotation.euler_angles();
        let meas = Isometry3::from_parts(
            Translation3::from(
                truth.translation.vector
                    + Vector3::new(
                        nz(pn.position_m, &mut rng),
                        nz(pn.position_m, &mut rng),
                        nz(pn.position_m, &mut rng),
                    ),
            ),
            UnitQuaternion::from_euler_angles(
                r + nz(pn.roll_pitch_rad, &mut rng),
                p + nz(pn.roll_pitch_rad, &mut rng),
                y + nz(pn.yaw_rad, &mut rng),
            ),
        );
        poses.push(SimPose {
            time_s: t,
            world_from_vehicle: meas,
            true_world_from_vehicle: truth,
            yaw_rate_rad_s: sc.drive.yaw_rate(t) + nz(pn.yaw_rate_rad_s, &mut rng),
            speed_m_s: sc.drive.speed_m_s + nz(pn.speed_m_s, &mut rng),
        });
    }
    let dirs = sc.lidar.directions();
    let mut sweeps = Vec::new();
    let ns = (dur * sc.sweep_rate_hz).floor() as usize;
    for k in 0..ns {
        for (s, ext) in sc.vehicle_from_lidar.iter().enumerate() {
            // Sensors are not synchronised: a small per-sensor offset.
            let t = (k as f64 + 0.5) / sc.sweep_rate_hz + 0.013 * s as f64;
            let truth = sc.drive.world_from_vehicle(t);
            let points = scan(&sc.scene, &sc.lidar, &dirs, &(truth * ext), &mut rng);
            sweeps.push(SimSweep { sensor: s, time_s: t, points, true_world_from_vehicle: truth });
        }
    }
    Data { sweeps, poses, true_vehicle_from_lidar: sc.vehicle_from_lidar.clone(), initial_vehicle_from_lidar: initial }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raycast_hits_box_and_ground() {
        let sc = Scene::asymmetric_target(Vector3::new(10.0, 0.0, 0.0));
        let o = Vector3::new(0.0, 0.0, 0.5);
        let r = sc.raycast(&o, &Vector3::x()).unwrap();
        assert!((r - 9.4).abs() < 1e-9);
        let d = Vector3::new(1.0, 0.0, -1.0).normalize();
        assert!((sc.raycast(&o, &d).unwrap() - 0.5 * 2f64.sqrt()).abs() < 1e-9);
    }

    #[test]
    fn paths_are_continuous() {
        for sc in [Scenario::u_turn(false), Scenario::s_curve(false), Scenario::straight(false)] {
            let d = sc.drive;
            let mut prev = d.world_from_vehicle(0.0);
            let n = 2000;
            for k in 1..=n {
                let t = d.duration_s() * k as f64 / n as f64;
                let p = d.world_from_vehicle(t);
                let step = (p.translation.vector - prev.translation.vector).norm();
                assert!(step < 1.1 * d.length_m() / n as f64, "jump at {t}");
                assert!(p.rotation.angle_to(&prev.rotation) < 0.02);
                prev = p;
            }
        }
    }
}
