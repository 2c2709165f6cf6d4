//! Static overlapping-view mode on the OpenCalib lidar2lidar road scenes (three LiDARs: top,
//! left, right; PCD binary_compressed). Calibrates every scene on its own, then prints the
//! spread between scenes, the point-to-plane residuals before / after, the reported standard
//! deviations, how every ICP pass ended, and the solve's wall and CPU seconds.
//!
//! `cargo run --profile test -p calib-multilidar --example opencalib_static -- <.../auto_calib/data>`
//!
//! Settings can be overridden for studies (defaults = `DirectConfig::default()`): environment
//! `MLS_VOXELS=0.8,0.4,0.2`, `MLS_GATE`, `MLS_K`, `MLS_ITERS`, `MLS_CAUCHY` (0 = from the MAD),
//! `MLS_SYM=1`, `MLS_PLANW=1`, `MLS_PLANRATIO`, `MLS_ROUNDS`, `MLS_CORR`, `MLS_GROUND=0`.
//!
//! The PCD reader here is a minimal example helper (binary and binary_compressed with LZF,
//! float x y z), not part of the estimator.

use calib_multilidar::direct::{DirectConfig, register_direct};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::path::Path;

fn lzf_decompress(input: &[u8], out_len: usize) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(out_len);
    let mut i = 0;
    while i < input.len() {
        let ctrl = input[i] as usize;
        i += 1;
        if ctrl < 32 {
            let n = ctrl + 1;
            let lit = input.get(i..i + n).ok_or("LZF literal past the end")?;
            out.extend_from_slice(lit);
            i += n;
        } else {
            let mut len = ctrl >> 5;
            if len == 7 {
                len += *input.get(i).ok_or("LZF length past the end")? as usize;
                i += 1;
            }
            let back = ((ctrl & 0x1f) << 8) + *input.get(i).ok_or("LZF offset past the end")? as usize + 1;
            i += 1;
            let start = out.len().checked_sub(back).ok_or("LZF back-reference before the start")?;
            for k in 0..len + 2 {
                let b = out[start + k];
                out.push(b);
            }
        }
    }
    if out.len() != out_len {
        return Err(format!("LZF: got {} bytes, header says {out_len}", out.len()));
    }
    Ok(out)
}

fn read_pcd(path: &Path) -> Result<Vec<Vector3<f64>>, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut fields = Vec::new();
    let mut sizes = Vec::new();
    let mut points = 0usize;
    let mut pos = 0usize;
    let mut data = String::new();
    while pos < bytes.len() {
        let end = bytes[pos..].iter().position(|&b| b == b'\n').map_or(bytes.len(), |e| pos + e);
        let line = String::from_utf8_lossy(&bytes[pos..end]).to_string();
        pos = end + 1;
        let mut it = line.split_whitespace();
        match it.next() {
            Some("FIELDS") => fields = it.map(str::to_string).collect(),
            Some("SIZE") => sizes = it.map(|s| s.parse::<usize>().unwrap_or(0)).collect(),
            Some("POINTS") => points = it.next().and_then(|s| s.parse().ok()).unwrap_or(0),
            Some("DATA") => {
                data = it.next().unwrap_or("").to_string();
                break;
            }
            _ => {}
        }
    }
    let stride: usize = sizes.iter().sum();
    let idx = |name: &str| fields.iter().position(|f| f == name).ok_or(format!("no field {name}"));
    let (ix, iy, iz) = (idx("x")?, idx("y")?, idx("z")?);
    let f32_at = |buf: &[u8], o: usize| f32::from_le_bytes([buf[o], buf[o + 1], buf[o + 2], buf[o + 3]]) as f64;
    let mut out = Vec::with_capacity(points);
    match data.as_str() {
        "binary" => {
            let off = |f: usize| sizes[..f].iter().sum::<usize>();
            for p in 0..points {
                let b = pos + p * stride;
                if b + stride > bytes.len() {
                    break;
                }
                out.push(Vector3::new(
                    f32_at(&bytes, b + off(ix)),
                    f32_at(&bytes, b + off(iy)),
                    f32_at(&bytes, b + off(iz)),
                ));
            }
        }
        "binary_compressed" => {
            let u32_at = |o: usize| u32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]) as usize;
            let (csize, usize_) = (u32_at(pos), u32_at(pos + 4));
            let raw = lzf_decompress(&bytes[pos + 8..pos + 8 + csize], usize_)?;
            // Structure of arrays: each field's values for all points, one field after another.
            let off = |f: usize| sizes[..f].iter().sum::<usize>() * points;
            for p in 0..points {
                out.push(Vector3::new(
                    f32_at(&raw, off(ix) + 4 * p),
                    f32_at(&raw, off(iy) + 4 * p),
                    f32_at(&raw, off(iz) + 4 * p),
                ));
            }
        }
        other => return Err(format!("PCD DATA {other} not supported")),
    }
    // Same range limits as config/multilidar_calibrator_opencalib.yaml (1 - 130 m).
    Ok(out.into_iter().filter(|p| p.iter().all(|v| v.is_finite()) && p.norm() > 1.0 && p.norm() < 130.0).collect())
}

fn iso(rpy_deg: [f64; 3], t: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_euler_angles(rpy_deg[0].to_radians(), rpy_deg[1].to_radians(), rpy_deg[2].to_radians()),
    )
}

/// CPU seconds of this thread (utime + stime from /proc, 10 ms ticks); 0 where unavailable.
fn thread_cpu_s() -> f64 {
    let Ok(s) = std::fs::read_to_string("/proc/thread-self/stat") else { return 0.0 };
    let Some(rest) = s.rsplit(')').next() else { return 0.0 };
    let f: Vec<&str> = rest.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|x| x.parse::<f64>().ok()).unwrap_or(0.0);
    // Fields after the name: state is index 0, utime 11, stime 12.
    (tick(11) + tick(12)) / 100.0
}

fn env_f(name: &str) -> Option<f64> {
    std::env::var(name).ok().and_then(|v| v.parse().ok())
}

fn config() -> DirectConfig {
    let mut c = DirectConfig::default();
    if let Ok(v) = std::env::var("MLS_VOXELS") {
        c.voxel_schedule_m = v.split(',').filter_map(|x| x.trim().parse().ok()).collect();
    }
    if let Some(v) = env_f("MLS_GATE") {
        c.gate_factor = v;
    }
    if let Some(v) = env_f("MLS_K") {
        c.normal_neighbours = v as usize;
    }
    if let Some(v) = env_f("MLS_ITERS") {
        c.max_iterations = v as usize;
    }
    if let Some(v) = env_f("MLS_CAUCHY") {
        c.cauchy_m = v;
    }
    if let Some(v) = env_f("MLS_SYM") {
        c.symmetric = v != 0.0;
    }
    if let Some(v) = env_f("MLS_PLANW") {
        c.planarity_weight = v != 0.0;
    }
    if let Some(v) = env_f("MLS_PLANRATIO") {
        c.planarity_ratio = v;
    }
    if let Some(v) = env_f("MLS_ROUNDS") {
        c.rounds = v as usize;
    }
    if let Some(v) = env_f("MLS_CORR") {
        c.correlation_length_m = v;
    }
    if let Some(v) = env_f("MLS_GROUND") {
        c.ground_align = v != 0.0;
    }
    c
}

fn main() -> Result<(), String> {
    let dir = std::env::args().nth(1).ok_or("usage: opencalib_static <auto_calib/data>")?;
    // Upstream initial guess (identical in all scenes): left and right relative to top.
    let init = vec![
        Isometry3::identity(),
        iso([0.0, 0.0, 90.0], [-0.06763169358385032, 0.6257701373941718, -0.35145357319239473]),
        iso([0.0, 0.0, -90.0], [-0.0001307057033816915, -0.4632752877792159, -0.46602840121078765]),
    ];
    let cfg = config();
    println!("{cfg:?}");
    let mut results: Vec<Vec<Isometry3<f64>>> = Vec::new();
    let (mut wall_sum, mut cpu_sum) = (0.0, 0.0);
    for scene in ["0001", "0002", "0003"] {
        let d = Path::new(&dir).join(scene);
        // File names carry time stamps in some scenes: the first file starting with the name.
        let find = |name: &str| -> Result<std::path::PathBuf, String> {
            let mut v: Vec<_> = std::fs::read_dir(&d)
                .map_err(|e| format!("{}: {e}", d.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.file_name().and_then(|f| f.to_str()).is_some_and(|f| f.starts_with(name) && f.ends_with(".pcd"))
                })
                .collect();
            v.sort();
            v.into_iter().next().ok_or(format!("no {name}*.pcd in {}", d.display()))
        };
        let mut clouds = Vec::new();
        for f in ["top", "left", "right"] {
            clouds.push(find(f).and_then(|p| read_pcd(&p))?);
        }
        let (t0, c0) = (std::time::Instant::now(), thread_cpu_s());
        let rep = register_direct(&clouds, &init, 0, &cfg);
        let (wall, cpu) = (t0.elapsed().as_secs_f64(), thread_cpu_s() - c0);
        wall_sum += wall;
        cpu_sum += cpu;
        let npts: Vec<usize> = clouds.iter().map(Vec::len).collect();
        println!("scene {scene} (solve {wall:.2} s wall, {cpu:.2} s CPU; points {npts:?}):");
        for s in 1..3 {
            let t = rep.vehicle_from_lidar[s];
            let (r, p, y) = t.rotation.euler_angles();
            let (b, a) = (rep.before[s], rep.after[s]);
            let c = rep.covariance[s];
            let std_t = (c[(0, 0)] + c[(1, 1)] + c[(2, 2)]).sqrt() * 100.0;
            let std_r = (c[(3, 3)] + c[(4, 4)] + c[(5, 5)]).sqrt().to_degrees();
            println!(
                "  sensor {s}: rpy ({:.3}, {:.3}, {:.3}) deg t ({:.4}, {:.4}, {:.4}) m; point-to-plane rms {:.4} -> {:.4} m, median |r| {:.4} -> {:.4} m ({} -> {} pairs); std {std_r:.3} deg {std_t:.2} cm; ground {}",
                r.to_degrees(),
                p.to_degrees(),
                y.to_degrees(),
                t.translation.x,
                t.translation.y,
                t.translation.z,
                b.rms_m,
                a.rms_m,
                b.median_abs_m,
                a.median_abs_m,
                b.count,
                a.count,
                rep.ground_aligned[s]
            );
            for tr in &rep.passes[s] {
                println!(
                    "    pass voxel {:.2} m: {} iterations, last step {:.1e}, {} pairs, cauchy {:.3} m",
                    tr.voxel_m, tr.iterations, tr.last_step, tr.pairs, tr.cauchy_m
                );
            }
        }
        results.push(rep.vehicle_from_lidar.clone());
    }
    println!("mean solve per scene: {:.2} s wall, {:.2} s CPU", wall_sum / 3.0, cpu_sum / 3.0);
    for s in 1..3 {
        let mut worst_r: f64 = 0.0;
        let mut worst_t: f64 = 0.0;
        for a in 0..results.len() {
            for b in a + 1..results.len() {
                let d = results[a][s].inverse() * results[b][s];
                worst_r = worst_r.max(d.rotation.angle().to_degrees());
                worst_t = worst_t.max((results[a][s].translation.vector - results[b][s].translation.vector).norm());
            }
        }
        println!("sensor {s}: largest difference between scenes {worst_r:.3} deg, {:.2} cm", worst_t * 100.0);
    }
    Ok(())
}
