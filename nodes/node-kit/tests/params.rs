//! Parameter specs and files: every file in config/ loads; unknown keys and out-of-range
//! values fail naming them.
#![allow(clippy::unwrap_used, clippy::expect_used)] // helpers outside #[test] fns
use std::io::Write;

use node_kit::{NodeSpec, ParamSpec, setup};

fn spec() -> NodeSpec {
    NodeSpec {
        name: "demo",
        description: "test",
        params: vec![
            ParamSpec::int("min_samples", 500).unit("samples").range(10.0, 1e6),
            ParamSpec::double("radius_m", 0.1).unit("m").range(0.01, 2.0),
            ParamSpec::string("model", "pinhole").choices(&["pinhole", "fisheye"]),
            ParamSpec::doubles("prior.xyz", &[0.0, 0.0, 0.0]).length(3),
        ],
    }
}

fn file(text: &str) -> tempfile::NamedTempFile {
    let mut f = tempfile::NamedTempFile::new().unwrap();
    f.write_all(text.as_bytes()).unwrap();
    f
}

fn args(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

#[test]
fn loads_wildcard_named_and_nested_sections_then_cli_overrides() {
    let f = file(
        "/**:\n  ros__parameters:\n    robot_id: r7\n/robot7/demo:\n  ros__parameters:\n    radius_m: 0.5\n    \
         prior:\n      xyz: [1.0, 2, 3.5]\nother_node:\n  ros__parameters:\n    whatever: 1\n",
    );
    let p = f.path().to_str().unwrap();
    let s = setup(&spec(), args(&["--ros-args", "--params-file", p, "-r", "__ns:=/robot7", "-p", "min_samples:=20"]))
        .unwrap();
    assert_eq!(s.params.str("robot_id"), "r7");
    assert_eq!(s.params.f64("radius_m"), 0.5);
    assert_eq!(s.params.f64s("prior.xyz"), vec![1.0, 2.0, 3.5]);
    assert_eq!(s.params.i64("min_samples"), 20);
    assert_eq!(s.output_dir, std::path::PathBuf::from("calib_out/demo"));
}

#[test]
fn unknown_key_names_key_and_file() {
    let f = file("demo:\n  ros__parameters:\n    radius: 0.5\n");
    let p = f.path().to_str().unwrap();
    let e = setup(&spec(), args(&["--ros-args", "--params-file", p])).unwrap_err().to_string();
    assert!(e.contains("\"radius\"") && e.contains(p) && e.contains("radius_m"), "{e}");
}

#[test]
fn out_of_range_and_wrong_type_name_key_and_range() {
    let e = setup(&spec(), args(&["--ros-args", "-p", "radius_m:=5.0"])).unwrap_err().to_string();
    assert!(e.contains("radius_m") && e.contains("[0.01, 2] m"), "{e}");
    let e = setup(&spec(), args(&["--ros-args", "-p", "model:=kb4"])).unwrap_err().to_string();
    assert!(e.contains("model") && e.contains("fisheye"), "{e}");
    let e = setup(&spec(), args(&["--ros-args", "-p", "min_samples:=abc"])).unwrap_err().to_string();
    assert!(e.contains("min_samples") && e.contains("integer"), "{e}");
    let e = setup(&spec(), args(&["--ros-args", "-p", "prior.xyz:=[1.0]"])).unwrap_err().to_string();
    assert!(e.contains("prior.xyz") && e.contains("3 numbers"), "{e}");
    let f = file("demo:\n  ros__parameters:\n    queue_depth: 0\n");
    let e = setup(&spec(), args(&["--ros-args", "--params-file", f.path().to_str().unwrap()])).unwrap_err();
    assert!(e.to_string().contains("queue_depth"), "{e}");
}

#[test]
fn section_without_ros_parameters_is_an_error() {
    let f = file("demo:\n  radius_m: 0.5\n");
    let e = setup(&spec(), args(&["--ros-args", "--params-file", f.path().to_str().unwrap()])).unwrap_err();
    assert!(e.to_string().contains("ros__parameters"), "{e}");
}

/// Every parameter file in the workspace's config/ is valid YAML of the ROS 2 shape
/// (`node: ros__parameters: {...}`). Checking values against each node's spec is done by that
/// node's own tests (node-kit does not know their specs).
#[test]
fn every_config_file_has_ros2_shape() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
    let Ok(entries) = std::fs::read_dir(&dir) else { return };
    for e in entries.flatten() {
        let p = e.path();
        if p.extension().is_none_or(|x| x != "yaml" && x != "yml") {
            continue;
        }
        let text = std::fs::read_to_string(&p).unwrap();
        let v: serde_norway::Value = serde_norway::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        let m = v.as_mapping().unwrap_or_else(|| panic!("{}: top level is not a map", p.display()));
        for (k, section) in m {
            assert!(section.get("ros__parameters").is_some(), "{}: section {k:?} has no ros__parameters", p.display());
        }
    }
}
