//! Static overlapping-view mode on the OpenCalib lidar2lidar road scenes (three LiDARs: top,
//! left, right; PCD binary_compressed). Calibrates every scene on its own, then prints the
//! spread between scenes and the point-to-plane residuals before / after.
//!
//! `cargo run --release -p calib-multilidar --example opencalib_static -- <.../auto_calib/data>`
//!
//! The PCD reader here is a minimal example helper (binary and binary_compressed with LZF,
//! float x y z), not part of the estimator.

use calib_multilidar::{Calibrator, Config, Mode, Observation, Sweep};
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
    Ok(out.into_iter().filter(|p| p.iter().all(|v| v.is_finite()) && p.norm() > 0.5).collect())
}

fn iso(rpy_deg: [f64; 3], t: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_euler_angles(rpy_deg[0].to_radians(), rpy_deg[1].to_radians(), rpy_deg[2].to_radians()),
    )
}

fn main() -> Result<(), String> {
    let dir = std::env::args().nth(1).ok_or("usage: opencalib_static <auto_calib/data>")?;
    // Upstream initial guess (identical in all scenes): left and right relative to top.
    let init = vec![
        Isometry3::identity(),
        iso([0.0, 0.0, 90.0], [-0.06763169358385032, 0.6257701373941718, -0.35145357319239473]),
        iso([0.0, 0.0, -90.0], [-0.0001307057033816915, -0.4632752877792159, -0.46602840121078765]),
    ];
    let mut results: Vec<Vec<Isometry3<f64>>> = Vec::new();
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
        let clouds = ["top", "left", "right"].map(|f| find(f).and_then(|p| read_pcd(&p)));
        let cfg = Config {
            initial_vehicle_from_lidar: init.clone(),
            mode: Mode::StaticOverlap { reference: 0 },
            ..Config::default()
        };
        let mut cal = Calibrator::new(cfg).map_err(|e| e.to_string())?;
        for (s, c) in clouds.into_iter().enumerate() {
            let c = c?;
            cal.push(Observation::Sweep(Sweep { sensor: s, time_s: 0.0, points: c, point_time_s: None }))
                .map_err(|e| e.to_string())?;
        }
        let t0 = std::time::Instant::now();
        let rep = cal.solve().map_err(|e| e.to_string())?;
        println!("scene {scene} ({:.2} s):", t0.elapsed().as_secs_f64());
        for s in 1..3 {
            let t = rep.estimate.reference_from_lidar[s];
            let (r, p, y) = t.rotation.euler_angles();
            let (b, a) = (rep.residuals.direct_before[s], rep.residuals.direct_after[s]);
            println!(
                "  sensor {s}: rpy ({:.3}, {:.3}, {:.3}) deg t ({:.4}, {:.4}, {:.4}) m; point-to-plane rms {:.4} -> {:.4} m, median |r| {:.4} -> {:.4} m ({} -> {} pairs)",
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
                a.count
            );
        }
        results.push(rep.estimate.reference_from_lidar.clone());
    }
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
