//! Key expressions: every topic, queryable and liveliness token of a namespace.

use thiserror::Error;

/// The nodes of a stack, in start order.
pub const NODES: [&str; 4] = ["plant", "perception", "controller", "learner"];

/// An invalid namespace.
#[derive(Debug, Error, PartialEq, Eq)]
#[error("invalid namespace `{ns}`: {reason}")]
pub struct KeyError {
    /// The namespace given.
    pub ns: String,
    /// What is wrong with it.
    pub reason: &'static str,
}

/// The key expressions of one namespace, `timeless/<ns>/…`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    root: String,
}

impl Keys {
    /// Keys under `timeless/<ns>`; `ns` may contain `/` but no wildcards and no empty chunk.
    pub fn new(ns: &str) -> Result<Self, KeyError> {
        let bad = |reason| Err(KeyError { ns: ns.to_string(), reason });
        if ns.is_empty() {
            return bad("must not be empty");
        }
        if ns.starts_with('/') || ns.ends_with('/') || ns.contains("//") {
            return bad("no leading, trailing or doubled `/`");
        }
        if ns.chars().any(|c| matches!(c, '*' | '$' | '?' | '#' | ' ')) {
            return bad("no `*`, `$`, `?`, `#` or spaces");
        }
        Ok(Self { root: format!("timeless/{ns}") })
    }

    fn key(&self, suffix: &str) -> String {
        format!("{}/{suffix}", self.root)
    }

    /// The plant's state (wall clock: periodic; sim time: each due sample).
    pub fn plant_state(&self) -> String {
        self.key("plant/state")
    }
    /// The delayed observation.
    pub fn obs(&self) -> String {
        self.key("perception/obs")
    }
    /// The controller's command.
    pub fn cmd(&self) -> String {
        self.key("controller/cmd")
    }
    /// The learner's latest policy.
    pub fn policy(&self) -> String {
        self.key("learner/policy")
    }
    /// Episode events.
    pub fn episode(&self) -> String {
        self.key("episode")
    }
    /// Evaluation results.
    pub fn eval(&self) -> String {
        self.key("eval")
    }
    /// Sim time: perception's schedule of due samples for the plant.
    pub fn schedule(&self) -> String {
        self.key("perception/schedule")
    }
    /// Queryable: the plant's specification.
    pub fn spec(&self) -> String {
        self.key("plant/spec")
    }
    /// Queryable: perception's specification (its interval distribution).
    pub fn perception_spec(&self) -> String {
        self.key("perception/spec")
    }
    /// Queryable: the controller's specification (its latency compensation).
    pub fn controller_spec(&self) -> String {
        self.key("controller/spec")
    }
    /// Perception's specification, published at every Start (the plant scores policies under it).
    pub fn perception_info(&self) -> String {
        self.key("perception/info")
    }
    /// The learner's report of each episode (model error, training time).
    pub fn report(&self) -> String {
        self.key("learner/report")
    }
    /// Queryable: the learner's position in the run (episode, attempt).
    pub fn position(&self) -> String {
        self.key("learner/position")
    }
    /// A node's heartbeat.
    pub fn heartbeat(&self, node: &str) -> String {
        self.key(&format!("heartbeat/{node}"))
    }
    /// Every heartbeat of the namespace.
    pub fn heartbeat_all(&self) -> String {
        self.key("heartbeat/*")
    }
    /// The node name of a heartbeat key of this namespace.
    pub fn node_of_heartbeat<'a>(&self, key: &'a str) -> Option<&'a str> {
        key.strip_prefix(&self.root)?.strip_prefix("/heartbeat/")
    }
    /// A node's liveliness token.
    pub fn alive(&self, node: &str) -> String {
        self.key(&format!("alive/{node}"))
    }
    /// Every liveliness token of the namespace.
    pub fn alive_all(&self) -> String {
        self.key("alive/*")
    }
    /// Everything in the namespace.
    pub fn all(&self) -> String {
        self.key("**")
    }
    /// The node name of a liveliness key of this namespace.
    pub fn node_of<'a>(&self, alive_key: &'a str) -> Option<&'a str> {
        alive_key.strip_prefix(&self.root)?.strip_prefix("/alive/")
    }
}
