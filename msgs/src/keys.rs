//! Key expressions: every topic, queryable and liveliness token of a namespace.

use thiserror::Error;

/// The nodes of a stack, in start order.
pub const NODES: [&str; 4] = ["plant", "perception", "controller", "learner"];

/// The largest fleet a launch file, the learner or viz accept.
pub const MAX_ROBOTS: u64 = 64;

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

    /// The keys of robot `robot` of this namespace's fleet, `timeless/<ns>/robot/<robot>/…`:
    /// its plant, perception and controller live there; the learner stays at the namespace.
    pub fn robot(&self, robot: u64) -> Self {
        Self { root: format!("{}/robot/{robot}", self.root) }
    }

    /// The keys of every robot of a fleet of `robots` (`None`: the stack's one robot, these keys).
    pub fn fleet(&self, robots: Option<u64>) -> Vec<Self> {
        match robots {
            None => vec![self.clone()],
            Some(robots) => (0..robots).map(|i| self.robot(i)).collect(),
        }
    }

    /// The launcher's and the learner's name of a node of robot `robot` (`robot/<i>/<node>`),
    /// or the plain name for the single robot of a stack without a fleet.
    pub fn robot_node(robot: Option<u64>, node: &str) -> String {
        match robot {
            Some(i) => format!("robot/{i}/{node}"),
            None => node.to_string(),
        }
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
    /// Every heartbeat of the namespace and of its fleet's robots.
    pub fn heartbeat_fleet(&self) -> String {
        self.key("**/heartbeat/*")
    }
    /// The node name of a heartbeat key of this namespace.
    pub fn node_of_heartbeat<'a>(&self, key: &'a str) -> Option<&'a str> {
        key.strip_prefix(&self.root)?.strip_prefix("/heartbeat/")
    }
    /// The node name of a heartbeat key of this namespace or of one of its robots
    /// (`robot/<i>/<node>`, as [`Self::robot_node`] names it).
    pub fn fleet_node_of_heartbeat(&self, key: &str) -> Option<String> {
        self.fleet_node(key, "heartbeat")
    }
    /// A node's liveliness token.
    pub fn alive(&self, node: &str) -> String {
        self.key(&format!("alive/{node}"))
    }
    /// Every liveliness token of the namespace.
    pub fn alive_all(&self) -> String {
        self.key("alive/*")
    }
    /// Every liveliness token of the namespace and of its fleet's robots.
    pub fn alive_fleet(&self) -> String {
        self.key("**/alive/*")
    }
    /// The node name of a liveliness key of this namespace or of one of its robots.
    pub fn fleet_node_of(&self, alive_key: &str) -> Option<String> {
        self.fleet_node(alive_key, "alive")
    }
    fn fleet_node(&self, key: &str, kind: &str) -> Option<String> {
        let rest = key.strip_prefix(&self.root)?.strip_prefix('/')?;
        let (robot, rest) = match rest.strip_prefix("robot/") {
            Some(r) => {
                let (i, rest) = r.split_once('/')?;
                (Some(i.parse::<u64>().ok()?), rest)
            }
            None => (None, rest),
        };
        let node = rest.strip_prefix(kind)?.strip_prefix('/')?;
        (!node.is_empty() && !node.contains('/')).then(|| Self::robot_node(robot, node))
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
