//! timeless-node: the one Zenoh shell every timeless node runs in.
//!
//! A node is a synchronous [`Machine`] (events and the time in, messages out, no I/O), built by
//! its `main` and handed to a [`Shell`], which owns the session, typed subscriptions and
//! queryables, publishers, the liveliness token, the heartbeat and the shutdown path. The one
//! Zenoh configuration builder ([`SessionConfig`]) and the wire ↔ core policy mapping live here too.

mod args;
mod config;
pub mod credentials;
mod delivery;
mod error;
mod gate;
mod inline;
mod learner_args;
mod machine;
pub mod reference_cache;
pub mod runtime;
pub mod scheduling;
mod shell;
pub mod wire;

pub use args::{named, Clock, CommonArgs};
pub use config::{Mode, SessionConfig};
pub use delivery::{Io, PubId, QueryId};
pub use error::{exit_code, is_usage, UsageError};
pub use gate::{EpisodeGate, StartVerdict};
pub use learner_args::{FitArg, LearnerArgs, RidgePenalty};
pub use machine::{Event, Machine, Rejections};
pub use reference_cache::CachedReferences;
pub use runtime::use_stack_runtime;
pub use shell::{Lane, Shell};

/// A loopback TCP port nothing listens on right now (for a router or a test's endpoint).
pub fn free_port() -> anyhow::Result<u16> {
    use anyhow::Context;
    let listener = std::net::TcpListener::bind("127.0.0.1:0").context("finding a free port")?;
    Ok(listener.local_addr().context("finding a free port")?.port())
}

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
