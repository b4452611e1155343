//! Flags every node takes.

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use timeless_msgs::ClockMode;

/// Which clock the stack runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ClockArg {
    /// Real time: latency and intervals come from the processes.
    Wall,
    /// The plant is the clock; lockstep, deterministic for a seed.
    Sim,
}

impl From<ClockArg> for ClockMode {
    fn from(c: ClockArg) -> Self {
        match c {
            ClockArg::Wall => ClockMode::WallClock,
            ClockArg::Sim => ClockMode::SimTime,
        }
    }
}

/// Connection and namespace flags shared by every node.
#[derive(Debug, Clone, Args)]
pub struct CommonArgs {
    /// Zenoh endpoints to connect to (the launcher's embedded router by default).
    #[arg(long, default_value = "tcp/127.0.0.1:7447", value_delimiter = ',')]
    pub connect: Vec<String>,
    /// Zenoh endpoints to listen on (none by default: nothing listens unless asked).
    #[arg(long, value_delimiter = ',')]
    pub listen: Vec<String>,
    /// Zenoh mode: `client` (through the router) or `peer`.
    #[arg(long, default_value = "client")]
    pub mode: String,
    /// A Zenoh configuration file (JSON5); the ZENOH_CONFIG environment variable also works.
    #[arg(long)]
    pub zenoh_config: Option<std::path::PathBuf>,
    /// Namespace: every key lives under timeless/<ns>/.
    #[arg(long, default_value = "default")]
    pub ns: String,
    /// Clock: `wall` (real time) or `sim` (plant is the clock, lockstep).
    #[arg(long, value_enum, default_value = "wall")]
    pub clock: ClockArg,
}

impl CommonArgs {
    /// The Zenoh configuration these flags describe.
    pub fn zenoh_config(&self) -> Result<zenoh::Config> {
        let mut config = match (&self.zenoh_config, std::env::var_os("ZENOH_CONFIG")) {
            (Some(path), _) => zenoh::Config::from_file(path)
                .map_err(|e| anyhow::anyhow!("{e}"))
                .with_context(|| format!("reading zenoh config {}", path.display()))?,
            (None, Some(_)) => zenoh::Config::from_env().map_err(|e| anyhow::anyhow!("{e}")).context("ZENOH_CONFIG")?,
            (None, None) => zenoh::Config::default(),
        };
        if !matches!(self.mode.as_str(), "client" | "peer" | "router") {
            anyhow::bail!("invalid value for `mode`: `{}` (expected client, peer or router)", self.mode);
        }
        let set = |config: &mut zenoh::Config, key: &str, value: String| {
            config.insert_json5(key, &value).map_err(|e| anyhow::anyhow!("zenoh config `{key}`: {e}"))
        };
        set(&mut config, "mode", format!("\"{}\"", self.mode))?;
        set(&mut config, "scouting/multicast/enabled", "false".into())?;
        let list = |v: &[String]| format!("[{}]", v.iter().map(|e| format!("\"{e}\"")).collect::<Vec<_>>().join(","));
        if !self.connect.is_empty() {
            set(&mut config, "connect/endpoints", list(&self.connect))?;
        }
        set(&mut config, "listen/endpoints", list(&self.listen))?;
        Ok(config)
    }
}
