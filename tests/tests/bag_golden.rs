//! Golden CDR from Python rosbags (scripts/golden/gen_cdr_golden.py, committed under
//! tests/golden/cdr): for every calib-msgs type, our encoding of the sample values is byte for
//! byte rosbags' `serialize_cdr`, our decode of rosbags' bytes (little and big endian) gives the
//! values back, each RIHS01 constant equals rosbags' `hash_rihs01`, and our schema text has the
//! fields and constants of rosbags' `generate_msgdef`.
// Test helpers outside #[test] fns: a failed unwrap is a test failure, which is the intent.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use arbicalib_tests::golden_dir;
use calib_bag::cdr;
use calib_msgs::RosMessage;
use serde::Serialize;
use serde::de::DeserializeOwned;

fn cdr_dir() -> std::path::PathBuf {
    golden_dir().join("cdr")
}

fn stem(ros_name: &str) -> String {
    ros_name.replace('/', "__")
}

fn read_json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Checks every sample of one type; returns how many byte comparisons were made.
fn check_type<T>() -> usize
where
    T: RosMessage + Serialize + DeserializeOwned + PartialEq + std::fmt::Debug,
{
    let dir = cdr_dir();
    let stem = stem(T::ROS_NAME);
    let samples: Vec<T> = serde_json::from_value(read_json(&dir.join(format!("{stem}.json"))))
        .unwrap_or_else(|e| panic!("{}: JSON does not match the calib-msgs struct: {e}", T::ROS_NAME));
    assert_eq!(samples.len(), 2, "{}: expected a typical and an edge sample", T::ROS_NAME);
    let mut compared = 0;
    for (i, value) in samples.iter().enumerate() {
        let le = std::fs::read(dir.join(format!("{stem}.{i}.bin"))).unwrap();
        let ours = cdr::encode(value).unwrap();
        assert_eq!(
            ours,
            le,
            "{} sample {i}: our CDR differs from rosbags' (ours {} bytes, rosbags {})",
            T::ROS_NAME,
            ours.len(),
            le.len()
        );
        let back: T = cdr::decode_exact(&le).unwrap_or_else(|e| panic!("{} sample {i}: {e}", T::ROS_NAME));
        assert_eq!(&back, value, "{} sample {i}: decode of rosbags' bytes", T::ROS_NAME);
        compared += 1;
        let be_path = dir.join(format!("{stem}.{i}.be.bin"));
        if be_path.exists() {
            let be = std::fs::read(&be_path).unwrap();
            let ours = cdr::encode_big_endian(value).unwrap();
            assert_eq!(ours, be, "{} sample {i}: big-endian CDR differs from rosbags'", T::ROS_NAME);
            let back: T = cdr::decode_exact(&be).unwrap_or_else(|e| panic!("{} BE sample {i}: {e}", T::ROS_NAME));
            assert_eq!(&back, value, "{} sample {i}: decode of rosbags' big-endian bytes", T::ROS_NAME);
            compared += 1;
        }
    }
    compared
}

macro_rules! golden_types {
    ($($ty:ty),* $(,)?) => {
        /// (ROS name, checker) of every type.
        fn all_types() -> Vec<(&'static str, fn() -> usize)> {
            vec![$((<$ty as RosMessage>::ROS_NAME, check_type::<$ty> as fn() -> usize)),*]
        }
    };
}

arbicalib_tests::all_msg_types!(golden_types);

#[test]
fn cdr_bytes_match_rosbags_for_every_type() {
    let mut compared = 0;
    for (_, check) in all_types() {
        compared += check();
    }
    // 40 types x 2 samples little endian + 6 types x 2 samples big endian.
    assert_eq!(compared, 40 * 2 + 6 * 2);
}

#[test]
fn golden_set_covers_the_registry_exactly() {
    let listed: BTreeSet<&str> = all_types().iter().map(|(n, _)| *n).collect();
    let registry: BTreeSet<&str> = calib_msgs::registry::TYPES.iter().map(|t| t.name).collect();
    assert_eq!(listed, registry, "the type list of this test and calib-msgs' registry differ");
    let files: BTreeSet<String> = std::fs::read_dir(cdr_dir())
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter_map(|f| f.strip_suffix(".json").map(str::to_string))
        .filter(|f| f != "hashes" && f != "schemas")
        .collect();
    let expected: BTreeSet<String> = registry.iter().map(|n| stem(n)).collect();
    assert_eq!(files, expected, "golden files and registry differ: regenerate with scripts/golden/gen_cdr_golden.py");
}

#[test]
fn rihs01_hashes_match_rosbags() {
    let hashes = read_json(&cdr_dir().join("hashes.json"));
    let mut bad = Vec::new();
    for info in calib_msgs::registry::TYPES {
        let theirs = hashes[info.name].as_str().unwrap_or_else(|| panic!("hashes.json lacks {}", info.name));
        if theirs != info.type_hash {
            bad.push(format!("{}: ours {} rosbags {theirs}", info.name, info.type_hash));
        }
    }
    assert!(bad.is_empty(), "RIHS01 mismatches:\n{}", bad.join("\n"));
}

/// One section of a schema text: (fields as (type, name), constants as (type, name, value)).
type Section = (Vec<(String, String)>, Vec<(String, String, String)>);

const PRIMITIVES: &[&str] = &[
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64",
    "uint64", "string", "wstring",
];

/// Field type with nested names fully qualified as `pkg/Type` (`Header` and package-relative
/// names resolved), array suffix kept.
fn qualify(ty: &str, package: &str) -> String {
    let split = ty.find('[').unwrap_or(ty.len());
    let (base, suffix) = ty.split_at(split);
    let base = if PRIMITIVES.contains(&base) || base.starts_with("string<=") {
        base.to_string()
    } else if let Some((p, t)) = base.split_once('/') {
        format!("{p}/{}", t.trim_start_matches("msg/"))
    } else if base == "Header" {
        "std_msgs/Header".to_string()
    } else {
        format!("{package}/{base}")
    };
    format!("{base}{suffix}")
}

/// A `ros2msg` schema (definition, then `====` + `MSG: pkg/Type` + definition per dependency)
/// as its sections in order; comments, blank lines and field defaults are ignored.
fn parse_schema(root: &str, text: &str) -> Vec<(String, Section)> {
    let sep = "=".repeat(80);
    let mut out = Vec::new();
    for (k, part) in text.split(&sep).enumerate() {
        let mut lines = part.lines().map(|l| l.split('#').next().unwrap_or("").trim()).filter(|l| !l.is_empty());
        let name = if k == 0 {
            root.replacen("/msg/", "/", 1)
        } else {
            let first = lines.next().unwrap_or("");
            first.strip_prefix("MSG: ").unwrap_or_else(|| panic!("section without MSG line: {first:?}")).to_string()
        };
        let package = name.split('/').next().unwrap_or("").to_string();
        let mut fields = Vec::new();
        let mut constants = Vec::new();
        for line in lines {
            let (ty, rest) = line.split_once(char::is_whitespace).unwrap_or_else(|| panic!("bad line {line:?}"));
            let rest = rest.trim();
            if let Some((cname, value)) = rest.split_once('=') {
                constants.push((qualify(ty, &package), cname.trim().to_string(), value.trim().to_string()));
            } else {
                let fname = rest.split_whitespace().next().unwrap_or("");
                fields.push((qualify(ty, &package), fname.to_string()));
            }
        }
        out.push((name, (fields, constants)));
    }
    out
}

#[test]
fn schema_text_has_the_fields_of_rosbags_msgdef() {
    let schemas = read_json(&cdr_dir().join("schemas.json"));
    let mut bad = Vec::new();
    for info in calib_msgs::registry::TYPES {
        let theirs = schemas[info.name].as_str().unwrap_or_else(|| panic!("schemas.json lacks {}", info.name));
        let ours = calib_msgs::schema_text(info.name).unwrap();
        let (ours, theirs) = (parse_schema(info.name, &ours), parse_schema(info.name, theirs));
        let ours_map: BTreeMap<_, _> = ours.iter().cloned().collect();
        let theirs_map: BTreeMap<_, _> = theirs.iter().cloned().collect();
        if ours_map != theirs_map {
            bad.push(format!("{}:\n  ours    {ours_map:?}\n  rosbags {theirs_map:?}", info.name));
            continue;
        }
        let order = |v: &[(String, Section)]| v.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>();
        if order(&ours) != order(&theirs) {
            bad.push(format!("{}: dependency order ours {:?} rosbags {:?}", info.name, order(&ours), order(&theirs)));
        }
    }
    assert!(bad.is_empty(), "schema differences:\n{}", bad.join("\n"));
}

#[test]
fn schema_parser_sees_fields_constants_and_nested_names() {
    // The comparison above is only as good as this parser: check it on a known text.
    let s = parse_schema(
        "arbicalib_msgs/msg/X",
        "# c\nuint8 A=1\nHeader header  # stamp\nProvenance p\nfloat64 w 1\nfloat64[9] k\n",
    );
    assert_eq!(s.len(), 1);
    let (fields, constants) = &s[0].1;
    assert_eq!(constants, &vec![("uint8".to_string(), "A".to_string(), "1".to_string())]);
    let names: Vec<_> = fields.iter().map(|(t, n)| format!("{t} {n}")).collect();
    assert_eq!(names, ["std_msgs/Header header", "arbicalib_msgs/Provenance p", "float64 w", "float64[9] k"]);
}
