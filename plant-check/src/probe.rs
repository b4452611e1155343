//! The checker's side of the wire: a plant process it started, and a Zenoh session that acts
//! as the rest of the stack toward it.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use timeless_msgs::{
    decode, encode, EpisodeEvent, EpisodeKind, EpisodeRequest, Header, Keys, PlantSpec, PlantState, Topic,
};
use zenoh::Wait;

/// A subscription whose samples queue until a check reads them (it lasts while it is held).
pub type Listener = zenoh::pubsub::Subscriber<flume::Receiver<zenoh::sample::Sample>>;

/// Zenoh's errors as anyhow's.
pub fn zerr(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow!("{e}")
}

/// A plant started by the checker, as the launcher starts one: in a process group of its own,
/// in peer mode listening on loopback, with the handed Zenoh configuration (credentials, link
/// rule, access control). Stopped (SIGTERM, then SIGKILL after 2 s) when dropped.
pub struct Plant {
    child: Child,
    /// Its process (and process group) id.
    pub pid: u32,
}

impl Plant {
    /// Starts `command` in namespace `ns` on `clock` with the session file `config` and `extra` flags.
    pub fn start(command: &[String], stack: &CheckStack, ns: &str, clock: &str, extra: &[&str]) -> Result<Self> {
        use std::os::unix::process::CommandExt;
        let child = Command::new(&command[0])
            .args(&command[1..])
            .arg(format!("--connect={}", stack.endpoint))
            .arg("--mode=peer")
            .arg("--listen=tcp/127.0.0.1:0")
            .arg(format!("--zenoh-config={}", stack.plant_config.display()))
            .arg(format!("--ns={ns}"))
            .arg(format!("--clock={clock}"))
            .args(extra)
            .process_group(0)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("starting {}", command[0]))?;
        let pid = child.id();
        Ok(Self { child, pid })
    }

    /// Its exit code, if it exits within `within` (`None`: killed by a signal, or still running).
    pub fn exit_within(&mut self, within: Duration) -> Result<Option<i32>, String> {
        let deadline = Instant::now() + within;
        loop {
            match self.child.try_wait() {
                Ok(Some(status)) => return Ok(status.code()),
                Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(10)),
                Ok(None) => return Err(format!("still running after {within:?}")),
                Err(e) => return Err(e.to_string()),
            }
        }
    }

    /// SIGTERM to the plant alone (not its group: its helpers are its business).
    pub fn terminate(&self) {
        // SAFETY: signalling a child we started.
        unsafe { libc::kill(self.pid as i32, libc::SIGTERM) };
    }

    /// The processes still in its process group (its helpers), waiting up to `grace` for them to go.
    pub fn survivors(&self, grace: Duration) -> Vec<String> {
        let deadline = Instant::now() + grace;
        loop {
            let left = group_members(self.pid);
            if left.is_empty() || Instant::now() >= deadline {
                return left;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// Live (not zombie) processes of process group `pgid`, as `pid command`.
fn group_members(pgid: u32) -> Vec<String> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Ok(stat) = std::fs::read_to_string(entry.path().join("stat")) else { continue };
        // pid (comm) state ppid pgrp …: comm may hold spaces, so split after its `)`.
        let Some((head, rest)) = stat.rsplit_once(')') else { continue };
        let fields: Vec<&str> = rest.split_whitespace().collect();
        if fields.len() > 2 && fields[0] != "Z" && fields[2] == pgid.to_string() {
            found.push(format!(
                "{} {}",
                head.split_whitespace().next().unwrap_or("?"),
                head.rsplit('(').next().unwrap_or("")
            ));
        }
    }
    found
}

impl Drop for Plant {
    fn drop(&mut self) {
        if !matches!(self.child.try_wait(), Ok(Some(_))) {
            self.terminate();
            if self.exit_within(Duration::from_secs(2)).is_err() {
                let _ = self.child.kill();
                let _ = self.child.wait();
            }
        }
        // Whatever it left behind goes too: a checked plant must not leak into the next check.
        // SAFETY: signalling the process group of a child we started.
        unsafe { libc::kill(-(self.pid as i32), libc::SIGKILL) };
    }
}

/// The stack a plant is checked in: an authenticating router with the launcher's access
/// control, the plant's handed configuration, and the sessions of the nodes the probe plays.
pub struct CheckStack {
    /// The router's endpoint.
    pub endpoint: String,
    /// The plant's configuration file (`--zenoh-config`).
    pub plant_config: std::path::PathBuf,
    secrets: timeless_node::credentials::Secrets,
    dir: std::path::PathBuf,
    _router: zenoh::Session,
}

impl CheckStack {
    /// Credentials for the stack's users in a private temporary folder, and the router.
    pub fn new() -> Result<Self> {
        use timeless_node::credentials::{Secrets, DEFAULT_USERS};
        let endpoint = format!("tcp/127.0.0.1:{}", timeless_node::free_port()?);
        let dir = std::env::temp_dir().join(format!("timeless-plant-check-{}", std::process::id()));
        let secrets = Secrets::generate(&dir, &DEFAULT_USERS)?;
        let mut router = timeless_node::SessionConfig::router(&endpoint);
        router.file = Some(secrets.write_session("router", true, &dir)?);
        let router = router.open().context("starting the router")?;
        let links = timeless_node::SessionConfig::peer(&["tcp/127.0.0.1:0"], &[&endpoint]);
        let plant_config = dir.join("plant-handed.json5");
        std::fs::write(&plant_config, secrets.node_config_json5("plant", &links)?)?;
        Ok(Self { endpoint, plant_config, secrets, dir, _router: router })
    }

    /// A client session of the router as node `user` (the probe plays learner, perception and controller).
    pub fn session(&self, user: &str) -> Result<zenoh::Session> {
        let mut config = timeless_node::SessionConfig::client(&self.endpoint);
        config.file = Some(self.secrets.write_session(user, false, &self.dir)?);
        config.open()
    }
}

impl Drop for CheckStack {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// The rest of the stack, as the plant sees it: a session per node it plays, each key
/// written by its writer's session (the router's access control takes nothing else).
pub struct Probe {
    /// The session that reads (and queries).
    pub session: zenoh::Session,
    writers: Vec<(String, zenoh::Session)>,
    /// The namespace's keys.
    pub keys: Keys,
    seq: u64,
}

impl Probe {
    /// A probe of namespace `keys` in `stack`.
    pub fn new(stack: &CheckStack, keys: Keys) -> Result<Self> {
        let writers = ["learner", "perception", "controller"]
            .into_iter()
            .map(|user| Ok((user.to_string(), stack.session(user)?)))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { session: stack.session("probe")?, writers, keys, seq: 0 })
    }

    /// The session that may write `key` (its writer's, from the key table).
    pub fn writer(&self, key: &str) -> &zenoh::Session {
        let writer = timeless_msgs::KEY_TABLE.iter().find(|e| self.keys.of(e) == key).map(|e| e.writers[0]);
        self.writers.iter().find(|(u, _)| Some(u.as_str()) == writer).map_or(&self.session, |(_, s)| s)
    }

    /// The next header.
    pub fn header(&mut self) -> Header {
        self.seq += 1;
        Header::new(self.seq, 0.0)
    }

    /// Publishes `msg` on `topic`.
    pub fn put<T: serde::Serialize>(&self, topic: &Topic<T>, msg: &T) -> Result<()> {
        self.writer(topic.key()).put(topic.key(), encode(msg)).wait().map_err(zerr)
    }

    /// Publishes the Shutdown of `episode` (the learner's last word).
    pub fn shutdown(&mut self, episode: u64) -> Result<()> {
        let kind = EpisodeKind::Shutdown;
        let ev = EpisodeEvent { header: self.header(), episode, attempt: 0, kind, policy_version: 0, samples: 0 };
        self.put(&self.keys.episode(), &ev)
    }

    /// Subscribes to `topic` with a queue the checks read at their pace.
    pub fn listen<T>(&self, topic: &Topic<T>) -> Result<Listener> {
        self.session.declare_subscriber(topic.key().to_string()).with(flume::unbounded()).wait().map_err(zerr)
    }

    /// Asks for the plant's spec until it answers (a plant takes a while to start), up to `patience`.
    pub fn spec(&mut self, patience: Duration) -> Result<PlantSpec> {
        let req = EpisodeRequest { header: self.header(), episode: 0 };
        let deadline = Instant::now() + patience;
        loop {
            let replies = self
                .session
                .get(self.keys.spec().key())
                .payload(encode(&req))
                .timeout(Duration::from_millis(500))
                .wait()
                .map_err(zerr)?;
            while let Ok(reply) = replies.recv() {
                if let Ok(sample) = reply.result() {
                    return decode::<PlantSpec>(&sample.payload().to_bytes())
                        .map_err(|e| anyhow!("the reply does not decode as a PlantSpec: {e}"));
                }
            }
            if Instant::now() > deadline {
                bail!("no reply on {} within {patience:?}", self.keys.spec().key());
            }
        }
    }

    /// Starts attempt `attempt` of `episode` (the learner's Start).
    pub fn start(&mut self, episode: u64, attempt: u64) -> Result<()> {
        let kind = EpisodeKind::Start;
        let ev = EpisodeEvent { header: self.header(), episode, attempt, kind, policy_version: episode, samples: 0 };
        self.put(&self.keys.episode(), &ev)
    }
}

/// The next state that decodes on `rx` within `timeout`.
pub fn next_state(rx: &flume::Receiver<zenoh::sample::Sample>, timeout: Duration) -> Option<PlantState> {
    let deadline = Instant::now() + timeout;
    while let Some(left) = deadline.checked_duration_since(Instant::now()) {
        let sample = rx.recv_timeout(left).ok()?;
        if let Ok(s) = decode::<PlantState>(&sample.payload().to_bytes()) {
            return Some(s);
        }
    }
    None
}
