//! The one Zenoh configuration builder: nodes, the launcher, the tests and the benches use it.

use std::path::PathBuf;

use anyhow::{anyhow, Context, Result};
use clap::ValueEnum;

/// How a session joins the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    /// Through a router (the launcher's embedded one by default).
    Client,
    /// Direct links to other peers (lower latency on one machine).
    Peer,
    /// A router: routes for clients.
    Router,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Self::Client => "client",
            Self::Peer => "peer",
            Self::Router => "router",
        }
    }
}

/// Everything a Zenoh session of timeless is configured from.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionConfig {
    /// Client, peer or router.
    pub mode: Mode,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// Endpoints to listen on (none unless asked: nothing listens beyond what the user names).
    pub listen: Vec<String>,
    /// A JSON5 configuration file to start from (else `ZENOH_CONFIG`, else Zenoh's defaults).
    pub file: Option<PathBuf>,
    /// Send every message in its own batch (lower latency at high rates, measured in stack-bench).
    pub batching: bool,
}

impl SessionConfig {
    /// A client of the router at `endpoint`.
    pub fn client(endpoint: &str) -> Self {
        Self { mode: Mode::Client, connect: vec![endpoint.into()], listen: vec![], file: None, batching: true }
    }

    /// A router listening on `endpoint`.
    pub fn router(endpoint: &str) -> Self {
        Self { mode: Mode::Router, connect: vec![], listen: vec![endpoint.into()], file: None, batching: true }
    }

    /// A peer listening on `listen` and connecting to `connect`.
    pub fn peer(listen: &[&str], connect: &[&str]) -> Self {
        Self {
            mode: Mode::Peer,
            connect: connect.iter().map(|s| s.to_string()).collect(),
            listen: listen.iter().map(|s| s.to_string()).collect(),
            file: None,
            batching: true,
        }
    }

    /// The Zenoh configuration: multicast scouting off, explicit endpoints only.
    pub fn build(&self) -> Result<zenoh::Config> {
        let mut config = match (&self.file, std::env::var_os("ZENOH_CONFIG")) {
            (Some(path), _) => zenoh::Config::from_file(path)
                .map_err(|e| anyhow!("{e}"))
                .with_context(|| format!("reading zenoh config {}", path.display()))?,
            (None, Some(_)) => zenoh::Config::from_env().map_err(|e| anyhow!("{e}")).context("ZENOH_CONFIG")?,
            (None, None) => zenoh::Config::default(),
        };
        let list = |v: &[String]| format!("[{}]", v.iter().map(|e| format!("\"{e}\"")).collect::<Vec<_>>().join(","));
        let mut set = |key: &str, value: String| {
            config.insert_json5(key, &value).map_err(|e| anyhow!("zenoh config `{key}`: {e}"))
        };
        set("mode", format!("\"{}\"", self.mode.name()))?;
        set("scouting/multicast/enabled", "false".into())?;
        set("connect/endpoints", list(&self.connect))?;
        set("listen/endpoints", list(&self.listen))?;
        // Of two peers that learn of each other, only one opens the link: when both did at
        // once, under authentication both links could be closed (seen: a node that never came
        // up), and otherwise one was refused with an error in the log.
        set(
            "scouting/gossip/autoconnect_strategy",
            r#"{ peer: { to_router: "always", to_peer: "greater-zid" } }"#.into(),
        )?;
        if !self.batching {
            set("transport/link/tx/batching/enabled", "false".into())?;
        }
        Ok(config)
    }

    /// Opens a session.
    pub fn open(&self) -> Result<zenoh::Session> {
        use zenoh::Wait;
        zenoh::open(self.build()?).wait().map_err(|e| anyhow!("{e}")).context("opening the zenoh session")
    }
}
