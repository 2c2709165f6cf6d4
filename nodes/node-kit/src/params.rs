//! Typed parameter specs, values, and loading from ROS 2 parameter YAML and `-p name:=value`.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A parameter value (the ROS parameter types a calibrator needs).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(untagged)]
pub enum ParamValue {
    /// bool.
    Bool(bool),
    /// integer.
    Int(i64),
    /// double.
    Double(f64),
    /// string.
    Str(String),
    /// double array.
    DoubleArray(Vec<f64>),
    /// string array.
    StrArray(Vec<String>),
}

impl ParamValue {
    fn type_name(&self) -> &'static str {
        match self {
            ParamValue::Bool(_) => "bool",
            ParamValue::Int(_) => "integer",
            ParamValue::Double(_) => "double",
            ParamValue::Str(_) => "string",
            ParamValue::DoubleArray(_) => "double array",
            ParamValue::StrArray(_) => "string array",
        }
    }
    /// As ros2-client's value type.
    pub fn to_ros(&self) -> ros2_client::ParameterValue {
        use ros2_client::ParameterValue as P;
        match self {
            ParamValue::Bool(b) => P::Boolean(*b),
            ParamValue::Int(i) => P::Integer(*i),
            ParamValue::Double(d) => P::Double(*d),
            ParamValue::Str(s) => P::String(s.clone()),
            ParamValue::DoubleArray(v) => P::DoubleArray(v.clone()),
            ParamValue::StrArray(v) => P::StringArray(v.clone()),
        }
    }
    /// From ros2-client's value type (`None` for types no spec uses).
    pub fn from_ros(v: &ros2_client::ParameterValue) -> Option<ParamValue> {
        use ros2_client::ParameterValue as P;
        Some(match v {
            P::Boolean(b) => ParamValue::Bool(*b),
            P::Integer(i) => ParamValue::Int(*i),
            P::Double(d) => ParamValue::Double(*d),
            P::String(s) => ParamValue::Str(s.clone()),
            P::DoubleArray(v) => ParamValue::DoubleArray(v.clone()),
            P::StringArray(v) => ParamValue::StrArray(v.clone()),
            P::IntegerArray(v) => ParamValue::DoubleArray(v.iter().map(|i| *i as f64).collect()),
            _ => return None,
        })
    }
}

impl std::fmt::Display for ParamValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ParamValue::Bool(b) => write!(f, "{b}"),
            ParamValue::Int(i) => write!(f, "{i}"),
            ParamValue::Double(d) => write!(f, "{d}"),
            ParamValue::Str(s) => write!(f, "{s:?}"),
            ParamValue::DoubleArray(v) => write!(f, "{v:?}"),
            ParamValue::StrArray(v) => write!(f, "{v:?}"),
        }
    }
}

/// Allowed values of a parameter.
#[derive(Debug, Clone, PartialEq)]
pub enum Range {
    /// Anything of the right type.
    Any,
    /// Inclusive numeric range (integers and doubles, and each element of a double array).
    Numeric {
        /// Minimum.
        min: f64,
        /// Maximum.
        max: f64,
    },
    /// One of these strings.
    Choices(Vec<String>),
    /// A double array of exactly this length, elements unrestricted.
    Length(usize),
}

/// Declaration of one parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamSpec {
    /// Name (dots for nesting, as ROS flattens YAML maps).
    pub name: String,
    /// Default value; fixes the type.
    pub default: ParamValue,
    /// Unit (`"s"`, `"rad/s"`, `"m"`, `"1"` for dimensionless, `""` for none).
    pub unit: String,
    /// Allowed values.
    pub range: Range,
    /// One-line description.
    pub description: String,
}

impl ParamSpec {
    fn new(name: &str, default: ParamValue) -> Self {
        ParamSpec { name: name.into(), default, unit: String::new(), range: Range::Any, description: String::new() }
    }
    /// A double.
    pub fn double(name: &str, default: f64) -> Self {
        Self::new(name, ParamValue::Double(default))
    }
    /// An integer.
    pub fn int(name: &str, default: i64) -> Self {
        Self::new(name, ParamValue::Int(default))
    }
    /// A bool.
    pub fn bool(name: &str, default: bool) -> Self {
        Self::new(name, ParamValue::Bool(default))
    }
    /// A string.
    pub fn string(name: &str, default: &str) -> Self {
        Self::new(name, ParamValue::Str(default.into()))
    }
    /// A double array.
    pub fn doubles(name: &str, default: &[f64]) -> Self {
        Self::new(name, ParamValue::DoubleArray(default.to_vec()))
    }
    /// A string array.
    pub fn strings(name: &str, default: &[&str]) -> Self {
        Self::new(name, ParamValue::StrArray(default.iter().map(|s| s.to_string()).collect()))
    }
    /// Set the unit.
    pub fn unit(mut self, unit: &str) -> Self {
        self.unit = unit.into();
        self
    }
    /// Inclusive numeric range.
    pub fn range(mut self, min: f64, max: f64) -> Self {
        self.range = Range::Numeric { min, max };
        self
    }
    /// Allowed strings.
    pub fn choices(mut self, choices: &[&str]) -> Self {
        self.range = Range::Choices(choices.iter().map(|s| s.to_string()).collect());
        self
    }
    /// Exact array length.
    pub fn length(mut self, n: usize) -> Self {
        self.range = Range::Length(n);
        self
    }
    /// Set the description.
    pub fn describe(mut self, text: &str) -> Self {
        self.description = text.into();
        self
    }

    fn range_text(&self) -> String {
        match &self.range {
            Range::Any => format!("any {}", self.default.type_name()),
            Range::Numeric { min, max } => format!("[{min}, {max}] {}", self.unit).trim_end().to_string(),
            Range::Choices(c) => format!("one of {c:?}"),
            Range::Length(n) => format!("{n} numbers"),
        }
    }

    /// Coerce a value to this spec's type and check its range.
    pub fn check(&self, source: &str, value: ParamValue) -> Result<ParamValue, ParamError> {
        let wrong = |v: &ParamValue| ParamError::WrongType {
            key: self.name.clone(),
            origin: source.into(),
            expected: self.default.type_name(),
            got: format!("{} {v}", v.type_name()),
        };
        let v = match (&self.default, value) {
            (ParamValue::Double(_), ParamValue::Int(i)) => ParamValue::Double(i as f64),
            (ParamValue::DoubleArray(_), ParamValue::StrArray(s)) if s.is_empty() => ParamValue::DoubleArray(vec![]),
            (d, v) if std::mem::discriminant(d) == std::mem::discriminant(&v) => v,
            (_, v) => return Err(wrong(&v)),
        };
        let bad = |shown: String| ParamError::OutOfRange {
            key: self.name.clone(),
            origin: source.into(),
            value: shown,
            allowed: self.range_text(),
        };
        match (&self.range, &v) {
            (Range::Numeric { min, max }, ParamValue::Double(d)) if !(d >= min && d <= max) => Err(bad(v.to_string())),
            (Range::Numeric { min, max }, ParamValue::Int(i)) if !((*i as f64) >= *min && (*i as f64) <= *max) => {
                Err(bad(v.to_string()))
            }
            (Range::Numeric { min, max }, ParamValue::DoubleArray(a)) if a.iter().any(|d| !(d >= min && d <= max)) => {
                Err(bad(v.to_string()))
            }
            (Range::Choices(c), ParamValue::Str(s)) if !c.contains(s) => Err(bad(v.to_string())),
            (Range::Length(n), ParamValue::DoubleArray(a)) if a.len() != *n => Err(bad(format!("{} numbers", a.len()))),
            _ => Ok(v),
        }
    }
}

/// A bad parameter. Every variant names the key and where it came from.
#[derive(Debug, thiserror::Error)]
pub enum ParamError {
    /// A key no spec declares.
    #[error("{origin}: unknown parameter {key:?} for node {node:?} (known: {known})")]
    Unknown {
        /// The key.
        key: String,
        /// File or command line.
        origin: String,
        /// Node name.
        node: String,
        /// Declared names.
        known: String,
    },
    /// A value outside the allowed range.
    #[error("{origin}: parameter {key:?} = {value} is out of range (allowed: {allowed})")]
    OutOfRange {
        /// The key.
        key: String,
        /// File or command line.
        origin: String,
        /// The value.
        value: String,
        /// The allowed range.
        allowed: String,
    },
    /// A value of the wrong type.
    #[error("{origin}: parameter {key:?} must be a {expected}, got {got}")]
    WrongType {
        /// The key.
        key: String,
        /// File or command line.
        origin: String,
        /// Expected type.
        expected: &'static str,
        /// What was given.
        got: String,
    },
    /// A file that cannot be read or parsed.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A `-p` argument without `:=`.
    #[error("-p {0:?}: expected name:=value")]
    Syntax(String),
}

/// The parameters of a node: specs and current values.
#[derive(Debug, Clone)]
pub struct Params {
    specs: Vec<ParamSpec>,
    values: BTreeMap<String, ParamValue>,
    node: String,
}

fn yaml_to_value(v: &serde_norway::Value) -> Option<ParamValue> {
    use serde_norway::Value as Y;
    Some(match v {
        Y::Bool(b) => ParamValue::Bool(*b),
        Y::Number(n) => match n.as_i64() {
            Some(i) if n.is_i64() || n.is_u64() => ParamValue::Int(i),
            _ => ParamValue::Double(n.as_f64()?),
        },
        Y::String(s) => ParamValue::Str(s.clone()),
        Y::Sequence(s) if s.is_empty() => ParamValue::StrArray(vec![]),
        Y::Sequence(s) if s.iter().all(|x| x.is_number()) => {
            ParamValue::DoubleArray(s.iter().filter_map(|x| x.as_f64()).collect())
        }
        Y::Sequence(s) if s.iter().all(|x| x.is_string()) => {
            ParamValue::StrArray(s.iter().filter_map(|x| x.as_str().map(String::from)).collect())
        }
        _ => return None,
    })
}

fn flatten(prefix: &str, v: &serde_norway::Value, out: &mut Vec<(String, serde_norway::Value)>) {
    if let serde_norway::Value::Mapping(m) = v {
        for (k, x) in m {
            let k = match k.as_str() {
                Some(s) => s.to_string(),
                None => format!("{k:?}"),
            };
            let name = if prefix.is_empty() { k } else { format!("{prefix}.{k}") };
            flatten(&name, x, out);
        }
    } else {
        out.push((prefix.to_string(), v.clone()));
    }
}

/// Whether a params-file top-level key applies to the node `fq_name` (`/ns/name`).
pub fn key_matches_node(key: &str, fq_name: &str) -> bool {
    let base = fq_name.rsplit('/').next().unwrap_or(fq_name);
    let key = key.trim();
    key == "/**"
        || key == "**"
        || key == fq_name
        || key == base
        || key.strip_prefix("/**/").is_some_and(|k| k == base)
        || (key.ends_with("/**") && fq_name.starts_with(key.trim_end_matches("**")))
}

impl Params {
    /// Defaults of `specs` for node `fq_name`.
    pub fn new(fq_name: &str, specs: Vec<ParamSpec>) -> Self {
        let values = specs.iter().map(|s| (s.name.clone(), s.default.clone())).collect();
        Params { specs, values, node: fq_name.to_string() }
    }

    /// The specs.
    pub fn specs(&self) -> &[ParamSpec] {
        &self.specs
    }

    /// Spec of `name`.
    pub fn spec(&self, name: &str) -> Option<&ParamSpec> {
        self.specs.iter().find(|s| s.name == name)
    }

    /// Set a value after checking it against its spec.
    pub fn set(&mut self, source: &str, name: &str, value: ParamValue) -> Result<(), ParamError> {
        let spec = self.spec(name).ok_or_else(|| ParamError::Unknown {
            key: name.into(),
            origin: source.into(),
            node: self.node.clone(),
            known: self.specs.iter().map(|s| s.name.as_str()).collect::<Vec<_>>().join(", "),
        })?;
        let v = spec.check(source, value)?;
        self.values.insert(name.to_string(), v);
        Ok(())
    }

    /// Apply a ROS 2 parameter file: every section whose key matches this node
    /// (`/**`, the node name, its fully qualified name) must have `ros__parameters`; all its
    /// keys must be declared and in range. Sections of other nodes are ignored.
    pub fn load_file(&mut self, path: &Path) -> Result<usize, ParamError> {
        let file_err = |reason: String| ParamError::File { path: path.to_path_buf(), reason };
        let text = std::fs::read_to_string(path).map_err(|e| file_err(e.to_string()))?;
        let doc: serde_norway::Value = serde_norway::from_str(&text).map_err(|e| file_err(e.to_string()))?;
        let serde_norway::Value::Mapping(top) = &doc else {
            return Err(file_err("top level must be a map of node names".into()));
        };
        let mut n = 0;
        let source = path.display().to_string();
        for (k, section) in top {
            let Some(key) = k.as_str() else { return Err(file_err(format!("node key {k:?} is not a string"))) };
            if !key_matches_node(key, &self.node) {
                continue;
            }
            let Some(params) = section.get("ros__parameters") else {
                return Err(file_err(format!("section {key:?} has no ros__parameters")));
            };
            let mut flat = Vec::new();
            flatten("", params, &mut flat);
            for (name, v) in flat {
                let value = yaml_to_value(&v).ok_or_else(|| ParamError::WrongType {
                    key: name.clone(),
                    origin: source.clone(),
                    expected: "bool, number, string or a list of numbers or strings",
                    got: format!("{v:?}"),
                })?;
                self.set(&source, &name, value)?;
                n += 1;
            }
        }
        Ok(n)
    }

    /// Apply `name:=value` (value parsed as a YAML scalar or list, as ROS does).
    pub fn set_from_arg(&mut self, arg: &str) -> Result<(), ParamError> {
        let (name, text) = arg.split_once(":=").ok_or_else(|| ParamError::Syntax(arg.into()))?;
        let v: serde_norway::Value =
            serde_norway::from_str(text).unwrap_or_else(|_| serde_norway::Value::String(text.into()));
        let value = yaml_to_value(&v).unwrap_or(ParamValue::Str(text.into()));
        self.set("command line", name.trim(), value)
    }

    /// Current value.
    pub fn get(&self, name: &str) -> Option<&ParamValue> {
        self.values.get(name)
    }
    /// A double (0.0 when undeclared or of another type: specs make that a bug, not input).
    pub fn f64(&self, name: &str) -> f64 {
        match self.values.get(name) {
            Some(ParamValue::Double(d)) => *d,
            Some(ParamValue::Int(i)) => *i as f64,
            _ => 0.0,
        }
    }
    /// An integer.
    pub fn i64(&self, name: &str) -> i64 {
        match self.values.get(name) {
            Some(ParamValue::Int(i)) => *i,
            _ => 0,
        }
    }
    /// A bool.
    pub fn bool(&self, name: &str) -> bool {
        matches!(self.values.get(name), Some(ParamValue::Bool(true)))
    }
    /// A string.
    pub fn str(&self, name: &str) -> &str {
        match self.values.get(name) {
            Some(ParamValue::Str(s)) => s,
            _ => "",
        }
    }
    /// A double array.
    pub fn f64s(&self, name: &str) -> Vec<f64> {
        match self.values.get(name) {
            Some(ParamValue::DoubleArray(v)) => v.clone(),
            _ => Vec::new(),
        }
    }
    /// All values, sorted by name.
    pub fn values(&self) -> &BTreeMap<String, ParamValue> {
        &self.values
    }

    /// The current values as a ROS 2 parameter file for this node.
    pub fn to_yaml(&self) -> String {
        let base = self.node.rsplit('/').next().unwrap_or(&self.node);
        let mut s = format!("{base}:\n  ros__parameters:\n");
        for spec in &self.specs {
            let v = &self.values[&spec.name];
            let shown = match v {
                ParamValue::Str(x) => format!("{x:?}"),
                ParamValue::StrArray(a) => format!("{a:?}"),
                ParamValue::DoubleArray(a) => {
                    format!("[{}]", a.iter().map(|d| format!("{d:?}")).collect::<Vec<_>>().join(", "))
                }
                ParamValue::Double(d) => format!("{d:?}"),
                other => other.to_string(),
            };
            s += &format!(
                "    # {} [{}] {}\n    {}: {shown}\n",
                spec.description,
                spec.unit,
                spec.range_text(),
                spec.name
            );
        }
        s
    }
}
