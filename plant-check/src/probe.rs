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

/// A plant started by the checker, stopped (SIGTERM, then SIGKILL after 2 s) when dropped.
pub struct Plant(Child);

impl Plant {
    /// Starts `command` as a client of `endpoint` in namespace `ns` on `clock`.
    pub fn start(command: &[String], endpoint: &str, ns: &str, clock: &str) -> Result<Self> {
        let child = Command::new(&command[0])
            .args(&command[1..])
            .arg(format!("--connect={endpoint}"))
            .arg("--mode=client")
            .arg(format!("--ns={ns}"))
            .arg(format!("--clock={clock}"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("starting {}", command[0]))?;
        Ok(Self(child))
    }
}

impl Drop for Plant {
    fn drop(&mut self) {
        // SAFETY: signalling a child we started.
        unsafe { libc::kill(self.0.id() as i32, libc::SIGTERM) };
        let deadline = Instant::now() + Duration::from_secs(2);
        while Instant::now() < deadline {
            if matches!(self.0.try_wait(), Ok(Some(_))) {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The rest of the stack, as the plant sees it.
pub struct Probe {
    /// The session.
    pub session: zenoh::Session,
    /// The namespace's keys.
    pub keys: Keys,
    seq: u64,
}

impl Probe {
    /// A probe in namespace `keys` on `session`.
    pub fn new(session: zenoh::Session, keys: Keys) -> Self {
        Self { session, keys, seq: 0 }
    }

    /// The next header.
    pub fn header(&mut self) -> Header {
        self.seq += 1;
        Header::new(self.seq, 0.0)
    }

    /// Publishes `msg` on `topic`.
    pub fn put<T: serde::Serialize>(&self, topic: &Topic<T>, msg: &T) -> Result<()> {
        self.session.put(topic.key(), encode(msg)).wait().map_err(zerr)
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
