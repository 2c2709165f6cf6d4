//! Every parameter file in `config/` loads into the node it is named after (`<node>*.yaml`),
//! and the same file with an unknown key is refused with a message naming the key. The node
//! binaries are the ones `cargo test --workspace` builds beside this test.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use std::path::{Path, PathBuf};
use std::process::Command;

const NODES: &[&str] =
    &["example_calibrator", "imu_calibrator", "sphere_calibrator", "multilidar_calibrator", "perspective_calibrator"];

fn bin_dir() -> PathBuf {
    // target/<profile>/deps/config_files-HASH -> target/<profile>
    let exe = std::env::current_exe().unwrap();
    exe.parent().and_then(Path::parent).unwrap().to_path_buf()
}

fn config_files() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "yaml" || x == "yml"))
        .collect();
    v.sort();
    v
}

fn node_of(file: &Path) -> &'static str {
    let stem = file.file_stem().unwrap().to_str().unwrap();
    NODES
        .iter()
        .copied()
        .filter(|n| stem.starts_with(n))
        .max_by_key(|n| n.len())
        .unwrap_or_else(|| panic!("{}: no node named like this file (one of {NODES:?})", file.display()))
}

fn run(node: &str, params: &Path) -> std::process::Output {
    let bin = bin_dir().join(node);
    assert!(bin.is_file(), "{} not built (run the workspace tests: cargo test --workspace)", bin.display());
    Command::new(&bin).args(["--print-params", "--ros-args", "--params-file"]).arg(params).output().unwrap()
}

#[test]
fn every_config_file_loads_into_its_node() {
    let files = config_files();
    assert!(!files.is_empty());
    for f in &files {
        let node = node_of(f);
        let o = run(node, f);
        assert!(o.status.success(), "{node} refused {}: {}", f.display(), String::from_utf8_lossy(&o.stderr));
        // The effective parameters include every value the file sets.
        let printed = String::from_utf8_lossy(&o.stdout);
        let file: serde_norway::Value = serde_norway::from_str(&std::fs::read_to_string(f).unwrap()).unwrap();
        let sec = &file[node]["ros__parameters"];
        if let Some(m) = sec.as_mapping() {
            for k in m.keys() {
                let k = k.as_str().unwrap();
                assert!(
                    printed.contains(k),
                    "{}: {k} not among {node}'s effective parameters:\n{printed}",
                    f.display()
                );
            }
        }
    }
}

#[test]
fn config_file_with_unknown_key_is_refused_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    for f in &config_files() {
        let node = node_of(f);
        let mut file: serde_norway::Value = serde_norway::from_str(&std::fs::read_to_string(f).unwrap()).unwrap();
        let m = file.as_mapping_mut().unwrap();
        let sec = m.entry(node.into()).or_insert_with(|| serde_norway::from_str("ros__parameters: {}").unwrap());
        sec["ros__parameters"]
            .as_mapping_mut()
            .unwrap()
            .insert("definitely_not_a_parameter".into(), serde_norway::Value::from(1));
        let bad = dir.path().join(f.file_name().unwrap());
        std::fs::write(&bad, serde_norway::to_string(&file).unwrap()).unwrap();
        let o = run(node, &bad);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{node} accepted an unknown key in {}", f.display());
        assert!(err.contains("definitely_not_a_parameter"), "{node}: error does not name the key: {err}");
    }
}
