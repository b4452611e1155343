//! A running node: its session, keys, liveliness token and typed messaging.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{anyhow, bail, Context, Result};
use serde::de::DeserializeOwned;
use serde::Serialize;
use timeless_msgs::{decode, encode, ClockMode, Header, Keys, Message};
use zenoh::liveliness::LivelinessToken;
use zenoh::Session;

use crate::CommonArgs;

/// Logs to stderr, `RUST_LOG` style (default `info`).
pub fn init_logging() {
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info,zenoh=warn".into());
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_target(false)
        .with_ansi(ansi)
        .with_writer(std::io::stderr)
        .try_init();
}

/// A node of the stack.
pub struct Node {
    /// The node's name (`plant`, `perception`, …).
    pub name: String,
    /// The Zenoh session.
    pub session: Session,
    /// Key expressions of the namespace.
    pub keys: Keys,
    /// The stack's clock.
    pub clock: ClockMode,
    malformed: Arc<AtomicU64>,
    seq: AtomicU64,
    token: std::sync::Mutex<Option<LivelinessToken>>,
}

impl Node {
    /// Opens the session; [`Node::announce`] declares the liveliness token once the node's
    /// subscriptions exist.
    pub async fn start(name: &str, args: &CommonArgs) -> Result<Self> {
        let keys = Keys::new(&args.ns).map_err(|e| anyhow!("invalid value for `ns`: {e}"))?;
        let config = args.zenoh_config()?;
        let session = zenoh::open(config).await.map_err(|e| anyhow!("{e}")).context("opening the zenoh session")?;
        Ok(Self {
            name: name.to_string(),
            session,
            keys,
            clock: args.clock.into(),
            malformed: Arc::new(AtomicU64::new(0)),
            seq: AtomicU64::new(0),
            token: std::sync::Mutex::new(None),
        })
    }

    /// Declares `timeless/<ns>/alive/<name>`. Call it after declaring the node's subscribers:
    /// the token travels the same link after them, so whoever sees it can publish to the node.
    pub async fn announce(&self) -> Result<()> {
        let token = self
            .session
            .liveliness()
            .declare_token(self.keys.alive(&self.name))
            .await
            .map_err(|e| anyhow!("{e}"))
            .context("declaring the liveliness token")?;
        *self.token.lock().expect("token lock") = Some(token);
        tracing::info!(node = self.name, "up");
        Ok(())
    }

    /// Waits until every node in `names` has announced itself.
    pub async fn wait_for_nodes(&self, names: &[&str], timeout: Duration) -> Result<()> {
        let sub = self
            .session
            .liveliness()
            .declare_subscriber(self.keys.alive_all())
            .history(true)
            .await
            .map_err(|e| anyhow!("{e}"))?;
        let mut missing: std::collections::HashSet<&str> = names.iter().copied().collect();
        let deadline = tokio::time::Instant::now() + timeout;
        while !missing.is_empty() {
            let sample = tokio::time::timeout_at(deadline, sub.recv_async())
                .await
                .map_err(|_| anyhow!("nodes {missing:?} did not come up within {timeout:?}"))?
                .map_err(|e| anyhow!("{e}"))?;
            if sample.kind() == zenoh::sample::SampleKind::Put {
                if let Some(node) = self.keys.node_of(sample.key_expr().as_str()) {
                    missing.remove(node);
                }
            }
        }
        Ok(())
    }

    /// A fresh header with this node's next sequence number.
    pub fn header(&self, sim_time: f64) -> Header {
        Header::new(self.seq.fetch_add(1, Ordering::Relaxed), sim_time)
    }

    /// Publishes a message on `key`.
    pub async fn put<T: Serialize>(&self, key: &str, msg: &T) -> Result<()> {
        self.session
            .put(key, encode(msg))
            .await
            .map_err(|e| anyhow!("{e}"))
            .with_context(|| format!("publishing on {key}"))
    }

    /// Decodes a payload, or logs and counts it as malformed and returns `None`.
    pub fn decode<T: DeserializeOwned + Message>(&self, what: &str, bytes: &[u8]) -> Option<T> {
        match decode::<T>(bytes) {
            Ok(msg) => Some(msg),
            Err(err) => {
                let count = self.malformed.fetch_add(1, Ordering::Relaxed) + 1;
                if count <= 10 || count % 100 == 0 {
                    tracing::warn!(what, count, "dropped malformed message: {err}");
                }
                None
            }
        }
    }

    /// A cheap handle that counts malformed messages from callbacks.
    pub fn malformed_counter(&self) -> Arc<AtomicU64> {
        self.malformed.clone()
    }

    /// Malformed messages so far.
    pub fn malformed(&self) -> u64 {
        self.malformed.load(Ordering::Relaxed)
    }

    /// Sends a query and decodes the first good reply.
    pub async fn query<Q: Serialize, R: DeserializeOwned + Message>(
        &self,
        key: &str,
        request: &Q,
        timeout: Duration,
    ) -> Result<R> {
        let replies = self
            .session
            .get(key)
            .payload(encode(request))
            .timeout(timeout)
            .await
            .map_err(|e| anyhow!("{e}"))
            .with_context(|| format!("querying {key}"))?;
        while let Ok(reply) = replies.recv_async().await {
            match reply.result() {
                Ok(sample) => match self.decode::<R>(key, &sample.payload().to_bytes()) {
                    Some(msg) => return Ok(msg),
                    None => continue,
                },
                Err(err) => {
                    bail!("{key} replied with an error: {}", String::from_utf8_lossy(&err.payload().to_bytes()))
                }
            }
        }
        bail!("no reply from {key} within {timeout:?} (is the node running?)")
    }

    /// Asks the plant for its specification, retrying for up to ~2.5 minutes while it starts.
    pub async fn plant_spec(&self) -> Result<timeless_msgs::PlantSpec> {
        let req = timeless_msgs::EpisodeRequest { header: self.header(0.0), episode: 0 };
        let mut last = None;
        for _ in 0..300 {
            match self.query(&self.keys.spec(), &req, Duration::from_millis(500)).await {
                Ok(spec) => return Ok(spec),
                Err(e) => last = Some(e),
            }
        }
        Err(last.unwrap_or_else(|| anyhow!("no reply from plant/spec")))
    }

    /// Closes a node shared by tasks: the session closes when the last handle is gone.
    pub async fn finish(node: Arc<Self>) {
        match Arc::try_unwrap(node) {
            Ok(node) => node.shutdown().await,
            Err(node) => tracing::info!(malformed = node.malformed(), "shutting down"),
        }
    }

    /// Logs the malformed-message count and closes the session.
    pub async fn shutdown(self) {
        tracing::info!(node = self.name, malformed = self.malformed(), "shutting down");
        let _ = self.session.close().await;
    }
}
