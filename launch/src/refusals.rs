//! The launcher's log of refused sessions. Zenoh reports a failed handshake (a missing or wrong
//! password, a certificate of another authority) only as a debug event of the embedded router's transport; this
//! layer turns it into a `[launch]` line with the remote address and Zenoh's reason.

use std::collections::VecDeque;
use std::fmt::Debug;
use std::sync::Mutex;

use tracing::field::{Field, Visit};
use tracing::{Event, Subscriber};
use tracing_subscriber::filter::{LevelFilter, Targets};
use tracing_subscriber::layer::{Context, Layer};

/// Incoming links remembered while their handshake runs (older ones are forgotten).
const PENDING: usize = 64;

#[derive(Default)]
struct Message(String);

impl Visit for Message {
    fn record_debug(&mut self, field: &Field, value: &dyn Debug) {
        if field.name() == "message" {
            self.0 = format!("{value:?}");
        }
    }
}

/// Writes `[launch] refused a Zenoh session from <address>: <reason>` for every refused
/// incoming session of the process's router.
#[derive(Default)]
pub struct RefusalLog {
    /// Remote addresses of links whose handshake has not finished, oldest first.
    pending: Mutex<VecDeque<String>>,
}

impl RefusalLog {
    /// The only events this layer needs (Zenoh's accept path), so nothing else is recorded.
    pub fn targets() -> Targets {
        Targets::new()
            .with_target("zenoh_transport::unicast::manager", LevelFilter::TRACE)
            .with_target("zenoh_transport::unicast::establishment::accept", LevelFilter::DEBUG)
            .with_target("zenoh_link_tls::unicast", LevelFilter::WARN)
    }

    /// Installs the layer as the process's subscriber (once; later calls do nothing).
    pub fn install() {
        use tracing_subscriber::layer::SubscriberExt;
        let subscriber = tracing_subscriber::registry().with(Self::default().with_filter(Self::targets()));
        let _ = tracing::subscriber::set_global_default(subscriber);
    }

    fn note(&self, message: &str) -> Option<String> {
        let mut pending = self.pending.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(link) = message.strip_prefix("Accepting link... ") {
            // `local => remote`
            let remote = link.rsplit(" => ").next().unwrap_or(link).to_string();
            if pending.len() == PENDING {
                pending.pop_front();
            }
            pending.push_back(remote);
            None
        } else if message.starts_with("New transport link accepted") {
            pending.retain(|remote| !message.contains(remote.as_str()));
            None
        } else if let Some(reason) = message.strip_suffix(". Hint: increase the system open file limit.") {
            // The TLS listener's accept error: a failed handshake (rustls names the reason, not
            // the address) or, rarely, the file limit the hint is about.
            Some(format!("[launch] refused a TLS connection: {reason}"))
        } else if message.contains("Auth extension") || message.contains("UsrPwd extension") {
            // Handshakes of one router rarely overlap: the oldest unfinished link is the one.
            let who = pending.pop_front().unwrap_or_else(|| "an unknown address".into());
            Some(format!("[launch] refused a Zenoh session from {who}: {message}"))
        } else {
            None
        }
    }
}

impl<S: Subscriber> Layer<S> for RefusalLog {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        let mut message = Message::default();
        event.record(&mut message);
        if let Some(line) = self.note(&message.0) {
            eprintln!("{line}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_handshake_names_the_remote_of_its_link() {
        let log = RefusalLog::default();
        assert_eq!(log.note("Accepting link... tcp/127.0.0.1:7447 => tcp/127.0.0.1:50001"), None);
        assert_eq!(log.note("Accepting link... tcp/127.0.0.1:7447 => tcp/127.0.0.1:50002"), None);
        assert_eq!(
            log.note(
                "New transport link accepted from a to b: Link { src: tcp/127.0.0.1:7447, dst: tcp/127.0.0.1:50001 }"
            ),
            None
        );
        let line = log.note("Auth extension - Recv OpenSyn. Expected extension.").unwrap();
        assert!(line.contains("tcp/127.0.0.1:50002") && line.contains("Expected extension"), "{line}");
        assert_eq!(log.note("something else"), None);
        let tls = log.note("invalid peer certificate: UnknownIssuer. Hint: increase the system open file limit.");
        assert_eq!(tls.as_deref(), Some("[launch] refused a TLS connection: invalid peer certificate: UnknownIssuer"));
    }
}
