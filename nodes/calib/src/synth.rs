//! `calib synth SCENARIO -o BAG`.
use std::path::Path;

use anyhow::Context;

const SCENARIOS: &[(&str, &str)] = &[(
    "basic",
    "IMU (still, then rotating) + 16-beam LiDAR over ground and a box + mono camera at a checkerboard wall",
)];

type Writer = fn(&str, &Path, u64, Option<f64>) -> Option<Result<u64, calib_bag::BagError>>;

/// Every scenario module: its list and its writer.
fn modules() -> [(&'static [(&'static str, &'static str)], Writer); 4] {
    use calib_synth::{imu_bag, multilidar_bag, perspective_bag, sphere_bag};
    [
        (imu_bag::SCENARIOS, imu_bag::write),
        (sphere_bag::SCENARIOS, sphere_bag::write),
        (multilidar_bag::SCENARIOS, multilidar_bag::write),
        (perspective_bag::SCENARIOS, perspective_bag::write),
    ]
}

fn all_scenarios() -> Vec<(&'static str, &'static str)> {
    let mut v: Vec<_> = SCENARIOS.to_vec();
    for (list, _) in modules() {
        v.extend_from_slice(list);
    }
    v
}

pub fn list() {
    for (name, what) in all_scenarios() {
        println!("{name:24} {what}");
    }
}

/// Options shared by the scenarios.
pub struct SynthArgs {
    pub seed: u64,
    pub duration_s: Option<f64>,
}

pub fn run(scenario: &str, out: &Path, args: SynthArgs) -> anyhow::Result<()> {
    let seed = args.seed;
    if let Some(d) = args.duration_s {
        anyhow::ensure!(d.is_finite() && d > 0.0 && d <= 3600.0, "--duration must be in (0, 3600] s, got {d}");
    }
    let spinner = indicatif::ProgressBar::new_spinner();
    spinner.set_message(format!("writing {scenario} to {}", out.display()));
    spinner.enable_steady_tick(std::time::Duration::from_millis(120));
    let n = match scenario {
        "basic" => {
            let mut cfg = calib_synth::basic::BasicConfig { seed, ..Default::default() };
            if let Some(d) = args.duration_s {
                cfg.duration_s = d;
            }
            calib_synth::basic::write_basic(out, &cfg).with_context(|| format!("writing {}", out.display()))?
        }
        other => match modules().iter().find_map(|(_, write)| write(other, out, seed, args.duration_s)) {
            Some(r) => r.with_context(|| format!("writing {}", out.display()))?,
            None => {
                spinner.finish_and_clear();
                let names: Vec<&str> = all_scenarios().iter().map(|(n, _)| *n).collect();
                anyhow::bail!("unknown scenario {other:?}; known: {}", names.join(", "));
            }
        },
    };
    spinner.finish_and_clear();
    println!("wrote {n} messages to {} (scenario {scenario}, seed {seed})", out.display());
    Ok(())
}
