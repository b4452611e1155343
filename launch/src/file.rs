//! The launch file: one typed schema, read and written here (tests and experiments write
//! theirs through [`LaunchSpec`] too). A node's table keys are that node's flags.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result};
use clap::ValueEnum;
use serde::{Deserialize, Serialize};
use timeless_msgs::NODES;
use timeless_node::{Clock, UsageError};

use crate::node::{NodeSpec, Restart};

/// How the nodes reach each other.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Links {
    /// Every node is a client of the router: two hops per message.
    Router,
    /// Every node is a peer listening on an ephemeral loopback port: direct links, one hop
    /// (the router still introduces them and serves outside clients).
    #[default]
    Peer,
}

/// The viz node: on (with its defaults), off, or on with its own flags.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum VizSetting {
    /// `viz = true` / `viz = false`.
    Enabled(bool),
    /// `[viz]` with the node's flags.
    Table(toml::Table),
}

impl Default for VizSetting {
    fn default() -> Self {
        Self::Enabled(true)
    }
}

/// Restarts per node unless its table says otherwise.
pub const DEFAULT_MAX_RESTARTS: u32 = 3;

/// A launch file as written: what [`LaunchSpec::parse`] reads and [`LaunchSpec::to_toml`] writes.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchSpec {
    /// Run name (runs/<name>-<timestamp>/); default: the launch file's stem.
    #[serde(default)]
    pub name: String,
    /// Namespace (default: the name).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ns: Option<String>,
    /// Embedded router port on 127.0.0.1 (0: a free one).
    #[serde(default)]
    pub port: u16,
    /// `wall` or `sim`.
    #[serde(default)]
    pub clock: Clock,
    /// `peer` (direct loopback links, the default) or `router` (every message through the router).
    #[serde(default)]
    pub links: Links,
    /// Zenoh user/password authentication with per-run credentials (default on): the router
    /// and every node admit only the stack's own sessions.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub auth: Option<bool>,
    /// Every link over Zenoh's TLS transport, mutually authenticated with certificates of the
    /// run's own authority (default off; needs `auth`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tls: Option<bool>,
    /// The plant's flags (+ `restart`, `max_restarts`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant: Option<toml::Table>,
    /// Perception's flags.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub perception: Option<toml::Table>,
    /// The controller's flags.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller: Option<toml::Table>,
    /// The learner's flags.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learner: Option<toml::Table>,
    /// A fleet of this many robots (each a plant, perception and controller under
    /// `timeless/<ns>/robot/<i>/`) feeding the one learner; absent: one robot, no fleet keys.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fleet: Option<u64>,
    /// A fleet's tasks: `same` (every plant has the plant table's seed, the default) or
    /// `offset` (robot i's plant has seed + i).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fleet_tasks: Option<String>,
    /// The Rerun recorder: `viz = false` leaves it out; a `[viz]` table holds its flags.
    #[serde(default)]
    pub viz: VizSetting,
}

/// A checked launch file.
#[derive(Debug, Clone)]
pub struct LaunchFile {
    /// Run name.
    pub name: String,
    /// Namespace.
    pub ns: String,
    /// Embedded router port (0: a free one).
    pub port: u16,
    /// The clock.
    pub clock: Clock,
    /// How the nodes reach each other.
    pub links: Links,
    /// Whether sessions authenticate (per-run credentials).
    pub auth: bool,
    /// Whether links run over TLS.
    pub tls: bool,
    /// The nodes, in start order.
    pub nodes: Vec<NodeSpec>,
}

fn flag_value(node: &str, key: &str, v: &toml::Value) -> Result<Option<String>, UsageError> {
    Ok(Some(match v {
        toml::Value::String(s) => s.clone(),
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(f) => f.to_string(),
        toml::Value::Boolean(true) => String::new(),
        toml::Value::Boolean(false) => return Ok(None),
        toml::Value::Array(items) => items
            .iter()
            .map(|i| flag_value(node, key, i).map(|o| o.unwrap_or_default()))
            .collect::<Result<Vec<_>, _>>()?
            .join(","),
        _ => return Err(UsageError::new(format!("{node}.{key}"), "tables and dates are not flags")),
    }))
}

impl LaunchSpec {
    /// A launch file named `name` on `clock`, with empty node tables.
    pub fn new(name: &str, clock: Clock) -> Self {
        Self { name: name.into(), clock, ..Self::default() }
    }

    /// Leaves the viz node out (or puts it back, with its defaults).
    pub fn with_viz(mut self, on: bool) -> Self {
        self.viz = VizSetting::Enabled(on);
        self
    }

    /// Sets the plant's nominal interval (perception delivers around it).
    pub fn dt(self, dt: f64) -> Self {
        self.set("plant", "dt", dt)
    }

    /// Sets `key = value` in a node's table.
    pub fn set(mut self, node: &str, key: &str, value: impl Into<toml::Value>) -> Self {
        let table = match node {
            "plant" => &mut self.plant,
            "perception" => &mut self.perception,
            "controller" => &mut self.controller,
            "learner" => &mut self.learner,
            "viz" => {
                if !matches!(self.viz, VizSetting::Table(_)) {
                    self.viz = VizSetting::Table(toml::Table::new());
                }
                let VizSetting::Table(t) = &mut self.viz else { unreachable!() };
                t.insert(key.into(), value.into());
                return self;
            }
            other => panic!("no node `{other}` in a launch file"),
        };
        table.get_or_insert_with(Default::default).insert(key.into(), value.into());
        self
    }

    /// The TOML text.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a launch spec is always representable in TOML")
    }

    /// Writes the TOML text to `path`.
    pub fn write(&self, path: &Path) -> Result<()> {
        std::fs::write(path, self.to_toml()).with_context(|| format!("writing {}", path.display()))
    }

    /// Parses and checks launch-file text.
    pub fn parse(text: &str) -> Result<LaunchFile> {
        Self::parse_named(text, "")
    }

    /// Parses and checks launch-file text; `default_name` names a run whose file has no `name`.
    pub fn parse_named(text: &str, default_name: &str) -> Result<LaunchFile> {
        let mut raw: Self = toml::from_str(text).map_err(|e| UsageError::new("launch file", e.to_string()))?;
        if raw.name.is_empty() {
            raw.name = default_name.to_string();
        }
        if raw.name.is_empty() {
            return Err(UsageError::new("name", "a launch file needs a name").into());
        }
        raw.check()
    }

    /// Checks every value, naming the first bad one.
    pub fn check(self) -> Result<LaunchFile> {
        let viz = match self.viz {
            VizSetting::Enabled(false) => None,
            VizSetting::Enabled(true) => Some(toml::Table::new()),
            VizSetting::Table(t) => Some(t),
        };
        let mut tables = vec![
            ("plant", self.plant),
            ("perception", self.perception),
            ("controller", self.controller),
            ("learner", self.learner),
        ];
        if viz.is_some() {
            tables.push(("viz", viz));
        }
        let mut nodes = Vec::new();
        for (name, table) in tables {
            let table = table.unwrap_or_default();
            let (mut on_failure, mut max_restarts) = (true, DEFAULT_MAX_RESTARTS);
            let mut flags = BTreeMap::new();
            let mut command = None;
            for (key, value) in &table {
                match key.as_str() {
                    "command" => {
                        let words: Option<Vec<String>> = match value {
                            toml::Value::String(s) => Some(vec![s.clone()]),
                            toml::Value::Array(a) => a.iter().map(|v| v.as_str().map(String::from)).collect(),
                            _ => None,
                        };
                        command = Some(words.filter(|w| !w.is_empty() && !w[0].is_empty()).ok_or_else(|| {
                            UsageError::new(format!("{name}.command"), "a program, or a list of program and arguments")
                        })?);
                    }
                    "restart" => {
                        on_failure = match value.as_str() {
                            Some("never") => false,
                            Some("on-failure") => true,
                            _ => {
                                return Err(UsageError::new(
                                    format!("{name}.restart"),
                                    "expected \"never\" or \"on-failure\"",
                                )
                                .into())
                            }
                        }
                    }
                    "max_restarts" => {
                        max_restarts = value
                            .as_integer()
                            .and_then(|i| u32::try_from(i).ok())
                            .ok_or_else(|| UsageError::new(format!("{name}.max_restarts"), "a count"))?;
                    }
                    _ => {
                        if let Some(v) = flag_value(name, key, value)? {
                            flags.insert(key.replace('_', "-"), v);
                        }
                    }
                }
            }
            let restart = if on_failure { Restart::OnFailure(max_restarts) } else { Restart::Never };
            let (name, kind) = (name.to_string(), name.to_string());
            nodes.push(NodeSpec { name, kind, flags: flags.into_iter().collect(), command, restart });
        }
        debug_assert!(nodes.len() >= NODES.len());
        if let Some(robots) = self.fleet {
            nodes = fleet_nodes(nodes, robots, self.fleet_tasks.as_deref().unwrap_or("same"))?;
        } else if self.fleet_tasks.is_some() {
            return Err(UsageError::new("fleet_tasks", "needs `fleet = N`").into());
        }
        let ns = self.ns.unwrap_or_else(|| self.name.clone());
        timeless_msgs::Keys::new(&ns).map_err(|e| UsageError::new("ns", e.to_string()))?;
        Ok(LaunchFile {
            name: self.name,
            ns,
            port: self.port,
            clock: self.clock,
            links: self.links,
            auth: self.auth.unwrap_or(true),
            tls: self.tls.unwrap_or(false),
            nodes,
        })
    }
}

/// The nodes of a fleet of `robots`: every robot node (plant, perception, controller) once per
/// robot, named `robot/<i>/<node>` and given `--robot i`; only robot 0's plant evaluates the
/// shared policy (one evaluation per update, whatever the fleet's size); the learner and viz
/// learn how many robots there are.
fn fleet_nodes(nodes: Vec<NodeSpec>, robots: u64, tasks: &str) -> Result<Vec<NodeSpec>, UsageError> {
    if !(1..=timeless_msgs::MAX_ROBOTS).contains(&robots) {
        return Err(UsageError::new(
            "fleet",
            format!("{robots} (a fleet has 1 to {} robots)", timeless_msgs::MAX_ROBOTS),
        ));
    }
    let offset = match tasks {
        "same" => false,
        "offset" => true,
        other => return Err(UsageError::new("fleet_tasks", format!("{other:?}: expected \"same\" or \"offset\""))),
    };
    let (robot_nodes, others): (Vec<NodeSpec>, Vec<NodeSpec>) =
        nodes.into_iter().partition(|n| timeless_msgs::ROBOT_NODES.contains(&n.kind.as_str()));
    let mut out = Vec::new();
    for i in 0..robots {
        for node in &robot_nodes {
            let mut node = node.clone();
            node.name = timeless_msgs::Keys::robot_node(Some(i), &node.kind);
            node.flags.push(("robot".into(), i.to_string()));
            if node.kind == "plant" {
                if offset {
                    let seed = match node.flags.iter().find(|(k, _)| k == "seed") {
                        None => 0,
                        Some((_, v)) => v.parse::<u64>().map_err(|_| UsageError::new("plant.seed", "an integer"))?,
                    };
                    node.flags.retain(|(k, _)| k != "seed");
                    node.flags.push(("seed".into(), (seed + i).to_string()));
                }
                if i > 0 {
                    node.flags.push(("skip-eval".into(), String::new()));
                }
            }
            out.push(node);
        }
    }
    for mut node in others {
        node.flags.retain(|(k, _)| k != "robots");
        node.flags.push(("robots".into(), robots.to_string()));
        out.push(node);
    }
    Ok(out)
}

/// What the command line changes in a launch file (`timeless-launch FILE --ns … --episodes …`).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct Overrides {
    /// Override the namespace of the launch file.
    #[arg(long)]
    pub ns: Option<String>,
    /// Override the clock of the launch file.
    #[arg(long, value_enum)]
    pub clock: Option<Clock>,
    /// Override how the nodes reach each other: `peer` (direct loopback links) or `router`.
    #[arg(long, value_enum)]
    pub links: Option<Links>,
    /// Leave the viz node (the Rerun recording) out.
    #[arg(long)]
    pub no_viz: bool,
    /// Override the learner's episode count.
    #[arg(long)]
    pub episodes: Option<u64>,
    /// Turn Zenoh authentication off for this run (the launch file's `auth = false`).
    #[arg(long)]
    pub no_auth: bool,
    /// Start only these nodes of the launch file, comma separated (e.g. `plant,perception` on the
    /// robot computer; in a fleet `robot/1/plant`, `robot/1` for robot 1's three nodes, or
    /// `robots` for every robot's). The others run elsewhere against the same router
    /// (`--connect`), and the launcher still waits for all of them; without the learner it ends
    /// when its own nodes have exited cleanly after the learner's shutdown.
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
}

/// Whether `--only` entry `only` selects node `name`: its name, `robot/<i>` for that fleet
/// robot's nodes, or `robots` for every robot's.
pub fn selected(only: &str, name: &str) -> bool {
    only == name
        || (only == "robots" && name.starts_with("robot/"))
        || name.strip_prefix(only).is_some_and(|rest| only.starts_with("robot/") && rest.starts_with('/'))
}

impl LaunchFile {
    /// Applies the command line's overrides, naming the first bad one.
    pub fn apply(&mut self, overrides: &Overrides) -> Result<(), UsageError> {
        if overrides.no_auth {
            self.auth = false;
        }
        if let Some(ns) = &overrides.ns {
            timeless_msgs::Keys::new(ns).map_err(|e| UsageError::new("ns", e.to_string()))?;
            self.ns = ns.clone();
        }
        if let Some(clock) = overrides.clock {
            self.clock = clock;
        }
        if let Some(links) = overrides.links {
            self.links = links;
        }
        if overrides.no_viz {
            self.nodes.retain(|n| n.name != "viz");
        }
        if let Some(episodes) = overrides.episodes {
            let learner = self.nodes.iter_mut().find(|n| n.name == "learner").expect("every launch file has one");
            learner.set_flag("episodes", episodes.to_string());
        }
        for name in &overrides.only {
            if !self.nodes.iter().any(|n| selected(name, &n.name)) {
                let known: Vec<&str> = self.nodes.iter().map(|n| n.name.as_str()).collect();
                let why = format!("no node `{name}` in the launch file (it has {})", known.join(", "));
                return Err(UsageError::new("only", why));
            }
        }
        Ok(())
    }

    /// The nodes this launcher starts: those `only` selects (all when it is empty).
    pub fn local_nodes(&self, only: &[String]) -> Vec<NodeSpec> {
        self.nodes.iter().filter(|n| only.is_empty() || only.iter().any(|o| selected(o, &n.name))).cloned().collect()
    }

    /// Reads and checks a launch file.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| UsageError::new("launch file", format!("cannot read {}: {e}", path.display())))?;
        let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        LaunchSpec::parse_named(&text, &stem).with_context(|| format!("in {}", path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_written_spec_reads_back_with_default_restarts() {
        let spec = LaunchSpec::new("t", Clock::Sim)
            .dt(0.02)
            .set("plant", "n", 4)
            .set("learner", "restart", "never")
            .set("perception", "err", 2.0);
        let file = LaunchSpec::parse(&spec.to_toml()).unwrap();
        assert_eq!((file.clock, file.ns.as_str()), (Clock::Sim, "t"));
        let plant = &file.nodes[0];
        assert_eq!(plant.flags, vec![("dt".into(), "0.02".into()), ("n".into(), "4".into())]);
        assert_eq!(plant.restart, Restart::OnFailure(DEFAULT_MAX_RESTARTS));
        assert_eq!(file.nodes[3].restart, Restart::Never);
        assert!(file.nodes[2].flags.is_empty());
        assert!(file.nodes.iter().all(|n| n.command.is_none()));
    }

    #[test]
    fn a_fleet_gives_each_robot_its_nodes_and_only_robot_0_evaluates() {
        let flag = |n: &NodeSpec, k: &str| n.flags.iter().find(|(key, _)| key == k).map(|(_, v)| v.clone());
        for (tasks, seeds) in [("same", ["5", "5"]), ("offset", ["5", "6"])] {
            let text = format!("name = \"x\"\nfleet = 2\nfleet_tasks = \"{tasks}\"\nviz = false\n[plant]\nseed = 5\n");
            let file = LaunchSpec::parse(&text).unwrap();
            let names: Vec<&str> = file.nodes.iter().map(|n| n.name.as_str()).collect();
            assert_eq!(
                names,
                [
                    "robot/0/plant",
                    "robot/0/perception",
                    "robot/0/controller",
                    "robot/1/plant",
                    "robot/1/perception",
                    "robot/1/controller",
                    "learner"
                ]
            );
            let plants: Vec<&NodeSpec> = file.nodes.iter().filter(|n| n.kind == "plant").collect();
            assert_eq!(plants.iter().map(|p| flag(p, "seed").unwrap()).collect::<Vec<_>>(), seeds, "{tasks}");
            assert_eq!((flag(plants[0], "skip-eval"), flag(plants[1], "skip-eval")), (None, Some(String::new())));
            assert!(file.nodes[..6]
                .iter()
                .zip([0, 0, 0, 1, 1, 1])
                .all(|(n, i)| flag(n, "robot") == Some(i.to_string())));
            assert_eq!(flag(&file.nodes[6], "robots").as_deref(), Some("2"));
            assert_eq!(file.nodes[6].user(), "learner");
            assert_eq!(file.nodes[3].user(), "robot-1-plant");
        }
    }

    #[test]
    fn a_node_table_may_name_any_command() {
        let text = "name = \"x\"\n[plant]\ncommand = [\"python3\", \"-m\", \"sim\"]\nseed = 3\n[controller]\ncommand = \"./ctl\"";
        let file = LaunchSpec::parse(text).unwrap();
        assert_eq!(file.nodes[0].command, Some(vec!["python3".into(), "-m".into(), "sim".into()]));
        assert_eq!(file.nodes[0].flags, vec![("seed".into(), "3".into())]);
        assert_eq!(file.nodes[2].command, Some(vec!["./ctl".into()]));
        let err = format!("{:#}", LaunchSpec::parse("name = \"x\"\n[plant]\ncommand = []").unwrap_err());
        assert!(err.contains("`plant.command`"), "{err}");
    }

    #[test]
    fn only_selects_a_node_a_robot_or_every_robot() {
        assert!(selected("plant", "plant"));
        assert!(selected("robot/1/plant", "robot/1/plant"));
        assert!(selected("robot/1", "robot/1/plant") && selected("robot/1", "robot/1/controller"));
        assert!(!selected("robot/1", "robot/10/plant"), "robot 1 is not robot 10");
        assert!(selected("robots", "robot/3/perception") && !selected("robots", "learner"));
        assert!(!selected("plant", "robot/0/plant") && !selected("learn", "learner"));
    }

    #[test]
    fn the_command_line_overrides_the_file_and_bad_overrides_name_their_flag() {
        let mut file = LaunchSpec::parse("name = \"x\"\n[learner]\nepisodes = 30").unwrap();
        let overrides = Overrides {
            ns: Some("other".into()),
            clock: Some(Clock::Sim),
            links: Some(Links::Router),
            no_viz: true,
            episodes: Some(3),
            no_auth: true,
            only: vec!["plant".into(), "learner".into()],
        };
        file.apply(&overrides).unwrap();
        assert_eq!((file.ns.as_str(), file.clock, file.links, file.auth), ("other", Clock::Sim, Links::Router, false));
        assert!(file.nodes.iter().all(|n| n.name != "viz"));
        let learner = file.nodes.iter().find(|n| n.name == "learner").unwrap();
        assert_eq!(learner.flags, vec![("episodes".to_string(), "3".to_string())]);
        let local: Vec<String> = file.local_nodes(&overrides.only).into_iter().map(|n| n.name).collect();
        assert_eq!(local, ["plant", "learner"]);
        for (bad, field) in [
            (Overrides { ns: Some("a b".into()), ..Default::default() }, "`ns`"),
            (Overrides { only: vec!["viz".into()], ..Default::default() }, "`only`"),
        ] {
            let err = file.apply(&bad).unwrap_err().to_string();
            assert!(err.contains(field), "{err}");
        }
    }

    #[test]
    fn bad_values_name_their_field() {
        for (text, field) in [
            ("name = \"x\"\ndt = 0.01", "unknown field `dt`"),
            ("name = \"x\"\nclock = \"lunar\"", "launch file"),
            ("name = \"x\"\n[plant]\nrestart = \"always\"", "`plant.restart`"),
            ("name = \"x\"\nns = \"a b\"", "`ns`"),
            ("name = \"x\"\n[plant]\nx = { a = 1 }", "`plant.x`"),
        ] {
            let err = format!("{:#}", LaunchSpec::parse(text).unwrap_err());
            assert!(err.contains(field), "{text}: {err}");
        }
    }

    #[test]
    fn the_committed_launch_files_parse_and_the_plants_differ_only_in_their_plant_table() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let mut names = Vec::new();
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") && path.file_name().unwrap() != "Cargo.toml" {
                LaunchFile::read(&path).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
                names.push(path.file_stem().unwrap().to_string_lossy().into_owned());
            }
        }
        assert!(names.len() >= 6, "{names:?}");
        let lqr = LaunchFile::read(&dir.join("lqr.toml")).unwrap();
        for other in [
            "cartpole.toml",
            "mujoco-cartpole.toml",
            "pendulum-swingup.toml",
            "cartpole-swingup.toml",
            "acrobot-swingup.toml",
        ] {
            let file = LaunchFile::read(&dir.join(other)).unwrap();
            let rest = |f: &LaunchFile| {
                f.nodes
                    .iter()
                    .filter(|n| n.name != "plant")
                    .map(|n| (n.name.clone(), n.flags.clone()))
                    .collect::<Vec<_>>()
            };
            assert_eq!(rest(&file), rest(&lqr), "{other} differs from lqr.toml outside [plant]");
            assert_eq!((file.clock, file.links, file.port), (lqr.clock, lqr.links, lqr.port));
        }
    }
}
