//! The launch file: one table per node whose keys mirror the node's flags.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{bail, Context, Result};
use serde::Deserialize;
use timeless_msgs::NODES;

/// When a node that died is started again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Restart {
    /// Never: the launcher stops everything and exits non-zero.
    Never,
    /// After a non-zero exit, up to a count.
    OnFailure(u32),
}

/// One node of the launch file.
#[derive(Debug, Clone)]
pub struct NodeSpec {
    /// `plant`, `perception`, `controller` or `learner`.
    pub name: String,
    /// Flags, in file order of keys (`key = v` becomes `--key v`).
    pub flags: Vec<(String, String)>,
    /// Restart policy.
    pub restart: Restart,
}

/// A parsed launch file.
#[derive(Debug, Clone)]
pub struct LaunchFile {
    /// Run name (runs/<name>-<timestamp>/).
    pub name: String,
    /// Namespace (default: the name).
    pub ns: String,
    /// Embedded router port (0: a free one).
    pub port: u16,
    /// `wall` or `sim`.
    pub clock: String,
    /// The nodes, in start order.
    pub nodes: Vec<NodeSpec>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    name: String,
    ns: Option<String>,
    #[serde(default)]
    port: u16,
    #[serde(default = "wall")]
    clock: String,
    /// Passed to every node that has a --dt flag (plant, perception).
    dt: Option<f64>,
    plant: Option<toml::Table>,
    perception: Option<toml::Table>,
    controller: Option<toml::Table>,
    learner: Option<toml::Table>,
}

fn wall() -> String {
    "wall".into()
}

fn flag_value(node: &str, key: &str, v: &toml::Value) -> Result<Option<String>> {
    Ok(Some(match v {
        toml::Value::String(s) => s.clone(),
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(f) => f.to_string(),
        toml::Value::Boolean(true) => String::new(),
        toml::Value::Boolean(false) => return Ok(None),
        toml::Value::Array(items) => items
            .iter()
            .map(|i| flag_value(node, key, i).map(|o| o.unwrap_or_default()))
            .collect::<Result<Vec<_>>>()?
            .join(","),
        _ => bail!("invalid value for `{node}.{key}`: tables and dates are not flags"),
    }))
}

impl LaunchFile {
    /// Reads and checks a launch file.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("invalid value for `launch file`: cannot read {}", path.display()))?;
        Self::parse(&text).with_context(|| format!("in {}", path.display()))
    }

    /// Parses launch-file text.
    pub fn parse(text: &str) -> Result<Self> {
        let raw: Raw = toml::from_str(text).map_err(|e| anyhow::anyhow!("invalid value in launch file: {e}"))?;
        if !matches!(raw.clock.as_str(), "wall" | "sim") {
            bail!("invalid value for `clock`: `{}` (expected wall or sim)", raw.clock);
        }
        if let Some(dt) = raw.dt {
            if !(dt.is_finite() && dt > 0.0) {
                bail!("invalid value for `dt`: {dt} (must be > 0)");
            }
        }
        let tables = [
            ("plant", raw.plant),
            ("perception", raw.perception),
            ("controller", raw.controller),
            ("learner", raw.learner),
        ];
        let mut nodes = Vec::new();
        for (name, table) in tables {
            let table = table.unwrap_or_default();
            let mut restart = Restart::Never;
            let mut max_restarts = 3u32;
            let mut flags = BTreeMap::new();
            for (key, value) in &table {
                match key.as_str() {
                    "restart" => {
                        restart = match value.as_str() {
                            Some("never") => Restart::Never,
                            Some("on-failure") => Restart::OnFailure(0),
                            _ => bail!("invalid value for `{name}.restart`: expected \"never\" or \"on-failure\""),
                        }
                    }
                    "max_restarts" => {
                        max_restarts = value
                            .as_integer()
                            .and_then(|i| u32::try_from(i).ok())
                            .ok_or_else(|| anyhow::anyhow!("invalid value for `{name}.max_restarts`: a count"))?;
                    }
                    _ => {
                        if let Some(v) = flag_value(name, key, value)? {
                            flags.insert(key.replace('_', "-"), v);
                        }
                    }
                }
            }
            if let (Some(dt), "plant" | "perception") = (raw.dt, name) {
                flags.entry("dt".into()).or_insert(dt.to_string());
            }
            let restart = match restart {
                Restart::OnFailure(_) => Restart::OnFailure(max_restarts),
                r => r,
            };
            nodes.push(NodeSpec { name: name.to_string(), flags: flags.into_iter().collect(), restart });
        }
        debug_assert_eq!(nodes.len(), NODES.len());
        let ns = raw.ns.unwrap_or_else(|| raw.name.clone());
        timeless_msgs::Keys::new(&ns).map_err(|e| anyhow::anyhow!("invalid value for `ns`: {e}"))?;
        Ok(Self { name: raw.name, ns, port: raw.port, clock: raw.clock, nodes })
    }
}
