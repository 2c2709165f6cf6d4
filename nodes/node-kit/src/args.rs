//! The command line as ROS 2 users type it:
//! `node [--bag PATH] [--output-dir DIR] [--ros-args --params-file F -p k:=v -r from:=to
//! -r __ns:=/x -r __node:=name --log-level LEVEL [--]]`.
use std::path::PathBuf;

use anyhow::{Context as _, Result, bail};

/// Parsed command line of a calibrator node.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NodeArgs {
    /// `--bag PATH`: run from a bag instead of DDS.
    pub bag: Option<PathBuf>,
    /// `--output-dir DIR` (default `calib_out/<node name>`).
    pub output_dir: Option<PathBuf>,
    /// `--no-progress`: no progress bar in bag mode.
    pub no_progress: bool,
    /// `-h` / `--help`.
    pub help: bool,
    /// `--print-params`: print the parameters as a ROS 2 parameter file and exit.
    pub print_params: bool,
    /// `--params-file` files, in order.
    pub params_files: Vec<PathBuf>,
    /// `-p name:=value`, in order (applied after the files).
    pub params: Vec<String>,
    /// `-r from:=to` topic remaps.
    pub remaps: Vec<(String, String)>,
    /// `-r __ns:=/x`.
    pub namespace: Option<String>,
    /// `-r __node:=name`.
    pub node_name: Option<String>,
    /// `--log-level` (a level, or `name:=level`).
    pub log_level: Option<String>,
}

/// Usage text shared by every calibrator.
pub const USAGE: &str = "\
usage: NODE [--bag PATH] [--output-dir DIR] [--no-progress] [--print-params]
            [--ros-args [--params-file FILE] [-p NAME:=VALUE] [-r FROM:=TO] [-r __ns:=/NS]
                        [-r __node:=NAME] [--log-level LEVEL] [--]]
  --bag PATH        read inputs from a rosbag2 MCAP (file or folder) as fast as possible,
                    write results, exit 0 only when a result was produced
  --output-dir DIR  result files (default calib_out/<node name>): result.yaml, result.json,
                    output.mcap";

fn split_assign(s: &str, what: &str) -> Result<(String, String)> {
    let (a, b) = s.split_once(":=").with_context(|| format!("{what} {s:?}: expected FROM:=TO"))?;
    Ok((a.to_string(), b.to_string()))
}

impl NodeArgs {
    /// Parse arguments (without the program name).
    pub fn parse<I: IntoIterator<Item = String>>(args: I) -> Result<NodeArgs> {
        let mut out = NodeArgs::default();
        let mut it = args.into_iter();
        let mut ros = false;
        while let Some(a) = it.next() {
            let mut value = |name: &str| it.next().with_context(|| format!("{name} needs a value"));
            if ros {
                match a.as_str() {
                    "--" => ros = false,
                    "--ros-args" => {}
                    "--params-file" => out.params_files.push(PathBuf::from(value("--params-file")?)),
                    "-p" | "--param" => out.params.push(value("-p")?),
                    "-r" | "--remap" => {
                        let (from, to) = split_assign(&value("-r")?, "-r")?;
                        match from.as_str() {
                            "__ns" => out.namespace = Some(to),
                            "__node" | "__name" => out.node_name = Some(to),
                            _ => out.remaps.push((from, to)),
                        }
                    }
                    "--log-level" => out.log_level = Some(value("--log-level")?),
                    "--enable-rosout-logs"
                    | "--disable-rosout-logs"
                    | "--disable-stdout-logs"
                    | "--enable-stdout-logs"
                    | "--disable-external-lib-logs" => {}
                    other => bail!("unknown --ros-args argument {other:?}\n{USAGE}"),
                }
                continue;
            }
            match a.as_str() {
                "--ros-args" => ros = true,
                "--bag" => out.bag = Some(PathBuf::from(value("--bag")?)),
                "--output-dir" => out.output_dir = Some(PathBuf::from(value("--output-dir")?)),
                "--no-progress" => out.no_progress = true,
                "--print-params" => out.print_params = true,
                "-h" | "--help" => out.help = true,
                other => bail!("unknown argument {other:?}\n{USAGE}"),
            }
        }
        Ok(out)
    }
}

/// Node name, namespace and remaps: resolves topic names the way rcl does.
#[derive(Debug, Clone, PartialEq)]
pub struct Names {
    /// Namespace, `/` or `/a/b` (no trailing slash).
    pub namespace: String,
    /// Node base name.
    pub node: String,
    remaps: Vec<(String, String)>,
}

impl Names {
    /// From a default node name and the parsed arguments.
    pub fn new(default_node: &str, args: &NodeArgs) -> Result<Names> {
        let mut namespace = args.namespace.clone().unwrap_or_else(|| "/".into());
        if !namespace.starts_with('/') {
            namespace.insert(0, '/');
        }
        while namespace.len() > 1 && namespace.ends_with('/') {
            namespace.pop();
        }
        let node = args.node_name.clone().unwrap_or_else(|| default_node.to_string());
        if node.is_empty() || node.contains('/') {
            bail!("node name {node:?} must be a non-empty name without '/'");
        }
        let mut n = Names { namespace, node, remaps: Vec::new() };
        n.remaps = args.remaps.iter().map(|(a, b)| (n.expand(a), n.expand(b))).collect();
        Ok(n)
    }

    /// `/ns/node`.
    pub fn fully_qualified(&self) -> String {
        if self.namespace == "/" { format!("/{}", self.node) } else { format!("{}/{}", self.namespace, self.node) }
    }

    /// Expand `~/x`, `x`, `/x` to a fully qualified name without remapping.
    pub fn expand(&self, name: &str) -> String {
        if let Some(rest) = name.strip_prefix("~/") {
            format!("{}/{rest}", self.fully_qualified())
        } else if name == "~" {
            self.fully_qualified()
        } else if name.starts_with('/') {
            name.to_string()
        } else if self.namespace == "/" {
            format!("/{name}")
        } else {
            format!("{}/{name}", self.namespace)
        }
    }

    /// Expand, then apply the first matching remap.
    pub fn resolve(&self, name: &str) -> String {
        let full = self.expand(name);
        if let Some((_, to)) = self.remaps.iter().find(|(from, _)| *from == full) {
            return to.clone();
        }
        // image_transport: remapping a base image topic moves its transport sub-topics too
        // (`-r image:=/cam/image_raw` also moves `image/compressed`).
        for transport in ["compressed", "compressedDepth", "theora", "zstd"] {
            if let Some(base) = full.strip_suffix(transport).and_then(|b| b.strip_suffix('/'))
                && let Some((_, to)) = self.remaps.iter().find(|(from, _)| from == base)
            {
                return format!("{to}/{transport}");
            }
        }
        full
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> NodeArgs {
        NodeArgs::parse(s.split_whitespace().map(String::from)).unwrap()
    }

    #[test]
    fn ros_args() {
        let a = parse(
            "--bag b.mcap --ros-args --params-file p.yaml -p x:=1 -r imu/data_raw:=/imu -r __ns:=/robot7 \
             -r __node:=cal --log-level debug -- --output-dir out",
        );
        assert_eq!(a.bag, Some("b.mcap".into()));
        assert_eq!(a.output_dir, Some("out".into()));
        assert_eq!(a.params, vec!["x:=1"]);
        assert_eq!(a.namespace.as_deref(), Some("/robot7"));
        let n = Names::new("example", &a).unwrap();
        assert_eq!(n.fully_qualified(), "/robot7/cal");
        assert_eq!(n.resolve("imu/data_raw"), "/imu");
        assert_eq!(n.resolve("~/progress"), "/robot7/cal/progress");
        assert_eq!(n.resolve("/tf_static"), "/tf_static");
        assert_eq!(n.resolve("camera/image_raw"), "/robot7/camera/image_raw");
        let a = parse("--ros-args -r image:=/cam/image_raw -r other/compressed:=/x");
        let n = Names::new("example", &a).unwrap();
        assert_eq!(n.resolve("image/compressed"), "/cam/image_raw/compressed");
        assert_eq!(n.resolve("other/compressed"), "/x");
        assert_eq!(n.resolve("image_compressed"), "/image_compressed");
        assert!(NodeArgs::parse(["--ros-args".into(), "--bogus".into()]).is_err());
        assert!(NodeArgs::parse(["--bogus".into()]).is_err());
    }
}
