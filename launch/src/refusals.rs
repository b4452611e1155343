//! The launcher's log of refused sessions. Zenoh reports a failed handshake (a missing or wrong
//! password, a certificate of another authority) only as a debug event of the embedded router's transport; this
//! layer turns it into a `[launch]` line with the remote address and Zenoh's reason. A message
//! the router's access control drops (a probe publishing, a node writing another's key) is
//! reported the same way, once per action and key.

use std::collections::VecDeque;
use std::fmt::Debug;
use std::sync::Mutex;

use tracing::field::{Field, Visit};
use tracing::{Event, Subscriber};
use tracing_subscriber::filter::{LevelFilter, Targets};
use tracing_subscriber::layer::{Context, Layer};

/// The last action Zenoh decides while it computes a key's permissions.
const LAST_CACHED: &str = "Declare Liveliness Subscriber (ingress)";

thread_local! {
    /// The key whose permissions this thread is computing (Zenoh does it in one go).
    static CACHING: std::cell::RefCell<Option<String>> = const { std::cell::RefCell::new(None) };
}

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
    /// The user of each session id, as the access control's log lines name them.
    users: Mutex<std::collections::HashMap<String, String>>,
    /// The denials already reported (`<action> on <key>`).
    denied: Mutex<std::collections::BTreeSet<String>>,
}

impl RefusalLog {
    /// The only events this layer needs (Zenoh's accept path), so nothing else is recorded.
    pub fn targets() -> Targets {
        Targets::new()
            .with_target("zenoh_transport::unicast::manager", LevelFilter::TRACE)
            .with_target("zenoh_transport::unicast::establishment::accept", LevelFilter::DEBUG)
            .with_target("zenoh_link_tls::unicast", LevelFilter::WARN)
            // Its decisions are trace events, allowed ones included: only denials are kept.
            .with_target("zenoh::net::routing::interceptor::access_control", LevelFilter::TRACE)
    }

    /// Installs the layer as the process's subscriber (once; later calls do nothing).
    pub fn install() {
        use tracing_subscriber::layer::SubscriberExt;
        let subscriber = tracing_subscriber::registry().with(Self::default().with_filter(Self::targets()));
        let _ = tracing::subscriber::set_global_default(subscriber);
    }

    fn note(&self, message: &str) -> Option<String> {
        if let Some(key) = message.strip_prefix("ACL (ingress): caching permissions for `") {
            CACHING.with(|c| *c.borrow_mut() = key.split_once('`').map(|(k, _)| k.to_string()));
            return None;
        }
        if let Some((who, verdict)) =
            message.split_once(" is unauthorized to ").or_else(|| message.split_once(" is authorized to "))
        {
            // `<zid> on Interface(lo)+Username(probe)+…`. While Zenoh computes a key's
            // permissions (every action in turn, the last a liveliness subscriber's) it logs
            // decisions for messages never sent: those are not denials.
            let key = verdict.rsplit(" on ").next().unwrap_or("");
            let computing = CACHING.with(|c| {
                let mut c = c.borrow_mut();
                let computing = c.as_deref() == Some(key);
                if computing && verdict.starts_with(LAST_CACHED) {
                    *c = None;
                }
                computing
            });
            if let Some((zid, user)) =
                who.split_once(" on ").and_then(|(zid, s)| Some((zid, s.split_once("Username(")?.1.split_once(')')?.0)))
            {
                self.users.lock().unwrap_or_else(|e| e.into_inner()).insert(zid.to_string(), user.to_string());
            }
            if computing || !message.contains(" is unauthorized to ") {
                return None;
            }
            let zid = who.strip_prefix("Using cached result: ").unwrap_or(who);
            let zid = zid.split_once(" on ").map_or(zid, |(z, _)| z);
            let user = self.users.lock().unwrap_or_else(|e| e.into_inner()).get(zid).cloned();
            let who = user.map_or_else(|| format!("session {zid}"), |u| format!("user `{u}`"));
            let mut denied = self.denied.lock().unwrap_or_else(|e| e.into_inner());
            // A forging tool repeats itself thousands of times: each action and key once.
            return denied
                .insert(verdict.to_string())
                .then(|| format!("[launch] denied by access control: {who} may not {verdict}"));
        }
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

    #[test]
    fn a_denied_message_is_reported_once_per_action_and_key_and_a_computed_permission_is_not() {
        let log = RefusalLog::default();
        let probe = "a1b2 on Interface(lo)+Username(probe)+Transport(Tcp)+a1b2";
        assert_eq!(log.note("ACL (ingress): caching permissions for `timeless/t/plant/state` ..."), None);
        for action in ["Query (ingress)", "Put (ingress)", LAST_CACHED] {
            let computed = format!("{probe} is unauthorized to {action} on timeless/t/plant/state");
            assert_eq!(log.note(&computed), None, "a permission computed for a key is no message dropped");
        }
        let dropped = format!("{probe} is unauthorized to Put (ingress) on timeless/t/plant/state");
        assert_eq!(
            log.note(&dropped).as_deref(),
            Some("[launch] denied by access control: user `probe` may not Put (ingress) on timeless/t/plant/state")
        );
        assert_eq!(log.note(&dropped), None, "once per action and key");
        let cached = log
            .note("Using cached result: a1b2 is unauthorized to Liveliness Token (ingress) on timeless/t/alive/plant");
        assert_eq!(
            cached.as_deref(),
            Some("[launch] denied by access control: user `probe` may not Liveliness Token (ingress) on timeless/t/alive/plant")
        );
        assert_eq!(log.note("Using cached result: a1b2 is authorized to Put (ingress) on timeless/t/eval"), None);
        let stranger =
            log.note("Using cached result: ffff is unauthorized to Put (ingress) on timeless/t/eval").unwrap();
        assert!(stranger.contains("session ffff"), "{stranger}");
    }
}
