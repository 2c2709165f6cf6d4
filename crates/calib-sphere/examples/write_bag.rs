//! Writes a `calib synth sphere-*` scenario (same code as the CLI) without building the CLI:
//! `cargo run -p calib-sphere --example write_bag -- sphere-basic bags/sphere_basic.mcap 1`
#![allow(clippy::print_stderr)]
fn main() -> std::process::ExitCode {
    let a: Vec<String> = std::env::args().collect();
    let (Some(name), Some(path)) = (a.get(1), a.get(2)) else {
        eprintln!("usage: write_bag SCENARIO OUT.mcap [SEED]");
        return std::process::ExitCode::FAILURE;
    };
    let seed = a.get(3).and_then(|s| s.parse().ok()).unwrap_or(1);
    match calib_synth::sphere_bag::write(name, std::path::Path::new(path), seed, None) {
        Some(Ok(n)) => {
            eprintln!("{n} messages written to {path}");
            std::process::ExitCode::SUCCESS
        }
        Some(Err(e)) => {
            eprintln!("{e}");
            std::process::ExitCode::FAILURE
        }
        None => {
            eprintln!("unknown scenario {name}");
            std::process::ExitCode::FAILURE
        }
    }
}
