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
    /// Its value on the command line and in a Zenoh configuration.
    pub fn name(self) -> &'static str {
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
        for (key, value) in self.settings() {
            config.insert_json5(key, &value.to_string()).map_err(|e| anyhow!("zenoh config `{key}`: {e}"))?;
        }
        Ok(config)
    }

    /// What this configuration sets, as (Zenoh configuration path, value): also written
    /// whole into the configuration file the launcher hands each node, so that a node in any
    /// language that opens its session from that file links exactly as the Rust nodes do.
    pub fn settings(&self) -> Vec<(&'static str, serde_json::Value)> {
        use serde_json::json;
        let mut settings = vec![
            ("mode", json!(self.mode.name())),
            ("scouting/multicast/enabled", json!(false)),
            ("connect/endpoints", json!(self.connect)),
            ("listen/endpoints", json!(self.listen)),
            // Of two peers that learn of each other, only one opens the link: when both did at
            // once, under authentication both links could be closed (seen: a node that never
            // came up), and otherwise one was refused with an error in the log.
            (
                "scouting/gossip/autoconnect_strategy",
                json!({ "peer": { "to_router": "always", "to_peer": "greater-zid" } }),
            ),
        ];
        if !self.batching {
            settings.push(("transport/link/tx/batching/enabled", json!(false)));
        }
        settings
    }

    /// [`SessionConfig::settings`] merged into the JSON object of a configuration file.
    pub fn write_into(&self, config: &mut serde_json::Value) {
        for (path, value) in self.settings() {
            let mut at = &mut *config;
            for part in path.split('/') {
                if !at.is_object() {
                    *at = serde_json::json!({});
                }
                at = at.as_object_mut().expect("made an object").entry(part).or_insert(serde_json::Value::Null);
            }
            *at = value;
        }
    }

    /// The session a node started with `flags` (`(key, value)`, the launcher's) opens: its
    /// `mode` (client unless given), `connect` and `listen`, the last of each winning.
    pub fn from_flags(flags: &[(String, String)]) -> Result<Self> {
        let last = |key: &str| flags.iter().rev().find(|(k, _)| k == key).map(|(_, v)| v.as_str());
        let mode = match last("mode") {
            None => Mode::Client,
            Some(m) => Mode::from_str(m, true).map_err(|_| anyhow!("mode `{m}`: client, peer or router"))?,
        };
        let endpoints = |key| {
            last(key).map_or_else(Vec::new, |v| v.split(',').filter(|e| !e.is_empty()).map(String::from).collect())
        };
        Ok(Self { mode, connect: endpoints("connect"), listen: endpoints("listen"), file: None, batching: true })
    }

    /// Opens a session.
    pub fn open(&self) -> Result<zenoh::Session> {
        use zenoh::Wait;
        zenoh::open(self.build()?).wait().map_err(|e| anyhow!("{e}")).context("opening the zenoh session")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_handed_file_holds_what_the_flags_set_and_zenoh_reads_it_back_the_same() {
        let flags: Vec<(String, String)> =
            [("connect", "tcp/127.0.0.1:7000"), ("mode", "peer"), ("listen", "tcp/127.0.0.1:0")]
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .to_vec();
        let session = SessionConfig::from_flags(&flags).unwrap();
        assert_eq!(session, SessionConfig::peer(&["tcp/127.0.0.1:0"], &["tcp/127.0.0.1:7000"]));
        let mut file =
            serde_json::json!({ "transport": { "auth": { "usrpwd": { "user": "plant", "password": "p" } } } });
        session.write_into(&mut file);
        let from_file = zenoh::Config::from_json5(&file.to_string()).unwrap();
        let built = session.build().unwrap();
        for (path, _) in session.settings() {
            assert_eq!(from_file.get_json(path).unwrap(), built.get_json(path).unwrap(), "{path}");
        }
        assert_eq!(from_file.get_json("transport/auth/usrpwd/user").unwrap(), "\"plant\"", "credentials kept");
        assert!(SessionConfig::from_flags(&[("mode".into(), "bogus".into())]).is_err());
    }
}
