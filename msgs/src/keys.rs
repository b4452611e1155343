//! Key expressions: every topic, queryable and liveliness token of a namespace, each paired
//! with its message type once, in the key table below ([`KEY_TABLE`], which the Python plant
//! reads from the `keys.json` [`key_table_json`] writes).

use std::marker::PhantomData;

use thiserror::Error;

use crate::types::*;

/// The nodes of one robot (a fleet has a set of them per robot), in start order.
pub const ROBOT_NODES: [&str; 3] = ["plant", "perception", "controller"];

/// The nodes of a stack, in start order: one robot's, then the learner.
pub const NODES: [&str; 4] = [ROBOT_NODES[0], ROBOT_NODES[1], ROBOT_NODES[2], "learner"];

/// Every node a stack can run: [`NODES`] and the viewer's recorder.
pub const ALL_NODES: [&str; 5] = [NODES[0], NODES[1], NODES[2], NODES[3], "viz"];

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

/// A key on which messages of type `M` are published.
#[derive(Debug, PartialEq, Eq)]
pub struct Topic<M> {
    key: String,
    message: PhantomData<fn() -> M>,
}

impl<M> Topic<M> {
    fn new(key: String) -> Self {
        Self { key, message: PhantomData }
    }

    /// The key expression.
    pub fn key(&self) -> &str {
        &self.key
    }
}

impl<M> Clone for Topic<M> {
    fn clone(&self) -> Self {
        Self::new(self.key.clone())
    }
}

/// A queryable: requests of type `Q`, replies of type `R`.
#[derive(Debug, PartialEq, Eq)]
pub struct Service<Q, R> {
    key: String,
    exchange: PhantomData<fn(Q) -> R>,
}

impl<Q, R> Service<Q, R> {
    fn new(key: String) -> Self {
        Self { key, exchange: PhantomData }
    }

    /// The key expression.
    pub fn key(&self) -> &str {
        &self.key
    }
}

impl<Q, R> Clone for Service<Q, R> {
    fn clone(&self) -> Self {
        Self::new(self.key.clone())
    }
}

/// One fixed key of a namespace: what travels on it and who writes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KeyEntry {
    /// The method of [`Keys`] that builds it.
    pub name: &'static str,
    /// The key below `timeless/<ns>/` (or a robot's `timeless/<ns>/robot/<i>/`).
    pub suffix: &'static str,
    /// `topic` (published) or `service` (a queryable).
    pub kind: &'static str,
    /// The message type (a service's request, then its reply).
    pub messages: &'static [&'static str],
    /// The nodes that publish on it (a service: the node that answers).
    pub writers: &'static [&'static str],
    /// The nodes that subscribe to it (a service: the nodes that query it). A node's shell
    /// refuses any other subscription; a tool (a viewer, a probe) may read every key.
    pub readers: &'static [&'static str],
    /// Whether it lives under a fleet robot's keys (`false`: always at the namespace).
    pub per_robot: bool,
}

macro_rules! key_table {
    ($($(#[$doc:meta])* $name:ident: $kind:ident<$($msg:ident),+> = $suffix:literal by [$($writer:literal),+] read by [$($reader:literal),*] $(, $scope:ident)?;)+) => {
        impl Keys {
            $($(#[$doc])* pub fn $name(&self) -> $kind<$($msg),+> {
                $kind::new(self.key($suffix))
            })+
        }

        /// Every fixed key of a namespace, once: the Rust side's methods of [`Keys`] and the
        /// Python side's `keys.json` are both made from it.
        pub const KEY_TABLE: &[KeyEntry] = &[$(KeyEntry {
            name: stringify!($name),
            suffix: $suffix,
            kind: key_table!(@kind $kind),
            messages: &[$(stringify!($msg)),+],
            writers: &[$($writer),+],
            readers: &[$($reader),*],
            per_robot: key_table!(@robot $($scope)?),
        }),+];
    };
    (@kind Topic) => { "topic" };
    (@kind Service) => { "service" };
    (@robot) => { true };
    (@robot stack) => { false };
}

key_table! {
    /// The plant's state (wall clock: periodic; sim time: each due sample).
    plant_state: Topic<PlantState> = "plant/state" by ["plant"] read by ["perception", "viz"];
    /// The delayed observation.
    obs: Topic<Observation> = "perception/obs" by ["perception"] read by ["controller", "learner", "viz"];
    /// The controller's command.
    cmd: Topic<Command> = "controller/cmd" by ["controller"] read by ["plant", "learner", "viz"];
    /// The learner's latest policy (a fleet's robots all follow the namespace's one).
    policy: Topic<PolicyMsg> = "learner/policy" by ["learner"] read by ["controller", "plant", "viz"], stack;
    /// Episode events from the learner: Start and Shutdown.
    episode: Topic<EpisodeEvent> = "episode" by ["learner"] read by ["plant", "perception", "controller", "viz"];
    /// Perception's End of an attempt (its last observation is out): its own key, since every
    /// key has one writer.
    episode_end: Topic<EpisodeEvent> = "perception/end" by ["perception"] read by ["controller", "learner", "viz"];
    /// Evaluation results (robot 0's plant evaluates a fleet's policy).
    eval: Topic<Eval> = "eval" by ["plant"] read by ["learner", "viz"];
    /// Sim time: perception's schedule of due samples for the plant.
    schedule: Topic<Schedule> = "perception/schedule" by ["perception"] read by ["plant"];
    /// Queryable: the plant's specification.
    spec: Service<EpisodeRequest, PlantSpec> = "plant/spec" by ["plant"] read by ["perception", "controller", "learner", "viz", "launch"];
    /// Queryable: perception's specification (its interval distribution).
    perception_spec: Service<EpisodeRequest, PerceptionSpec> = "perception/spec" by ["perception"] read by ["learner"];
    /// Queryable: the controller's specification (its latency compensation).
    controller_spec: Service<EpisodeRequest, ControllerSpec> = "controller/spec" by ["controller"] read by ["learner"];
    /// Perception's specification, published at every Start (the plant scores policies under it).
    perception_info: Topic<PerceptionSpec> = "perception/info" by ["perception"] read by ["plant"];
    /// The learner's report of each episode (model error, training time).
    report: Topic<LearnerReport> = "learner/report" by ["learner"] read by ["viz"], stack;
    /// Queryable: the learner's position in the run (episode, attempt).
    position: Service<EpisodeRequest, RunPosition> = "learner/position" by ["learner"] read by [], stack;
}

/// A stack node subscribing to (or querying) a key the table does not list it as reading.
#[derive(Debug, Error, PartialEq, Eq)]
#[error("{node} may not read {key}: the key table (msgs/src/keys.rs) lists its readers as [{readers}]")]
pub struct ReadError {
    /// The node.
    pub node: String,
    /// The key.
    pub key: String,
    /// Who may read it.
    pub readers: String,
}

impl KeyEntry {
    /// The fixed key `key` (a full key expression of any namespace or robot) is an instance of.
    pub fn of_key(key: &str) -> Option<&'static KeyEntry> {
        KEY_TABLE.iter().find(|e| key.strip_suffix(e.suffix).is_some_and(|rest| rest.ends_with('/')))
    }
}

/// Whether `node` (a name as a shell has it: `plant`, or a fleet's `robot/<i>/plant`) may read
/// `key`. A stack node ([`ALL_NODES`]) reads only what the table lists for it; any other
/// session (a viewer, a probe, a tool) reads every key, as the access control allows.
pub fn may_read(node: &str, key: &str) -> Result<(), ReadError> {
    let kind = node.rsplit('/').next().unwrap_or(node);
    let Some(entry) = KeyEntry::of_key(key) else { return Ok(()) };
    if !ALL_NODES.contains(&kind) || entry.readers.contains(&kind) {
        return Ok(());
    }
    Err(ReadError { node: node.to_string(), key: key.to_string(), readers: entry.readers.join(", ") })
}

/// docs/security.md's table of keys, writers and readers, made from [`KEY_TABLE`] (the doc
/// carries it verbatim; a test compares them).
pub fn security_key_table() -> String {
    let mut out = String::from(
        "| key (under `timeless/<ns>/`, a robot's under `robot/<i>/`) | kind | writer (user) | readers |\n|---|---|---|---|\n",
    );
    for e in KEY_TABLE {
        let at = if e.per_robot { "" } else { " (at the namespace)" };
        let readers = if e.readers.is_empty() { "tools".to_string() } else { e.readers.join(", ") };
        out += &format!("| `{}`{at} | {} | {} | {readers} |\n", e.suffix, e.kind, e.writers.join(", "));
    }
    out += "| `heartbeat/<node>` | topic | that node | launch |\n";
    out += "| `alive/<node>` | liveliness token | that node | launch, learner, viz |\n";
    out
}

/// The key table as JSON, for the Python side (`nodes/plant-sdk/…/keys.json`): the schema
/// version, the roots and every fixed key, then the per-node keys.
pub fn key_table_json() -> String {
    let list = |items: &[&str]| items.iter().map(|i| format!("\"{i}\"")).collect::<Vec<_>>().join(", ");
    let entries: Vec<String> = KEY_TABLE
        .iter()
        .map(|e| {
            format!(
                "    \"{}\": {{\"suffix\": \"{}\", \"kind\": \"{}\", \"messages\": [{}], \"writers\": [{}], \"per_robot\": {}}}",
                e.name,
                e.suffix,
                e.kind,
                list(e.messages),
                list(e.writers),
                e.per_robot
            )
        })
        .collect();
    format!(
        "{{\n  \"schema\": {SCHEMA_VERSION},\n  \"stack_root\": \"timeless/{{ns}}\",\n  \"robot_root\": \"timeless/{{ns}}/robot/{{robot}}\",\n  \"keys\": {{\n{}\n  }},\n  \"per_node\": {{\"heartbeat\": \"heartbeat/{{node}}\", \"alive\": \"alive/{{node}}\"}}\n}}\n",
        entries.join(",\n")
    )
}

/// The key expressions of one namespace, `timeless/<ns>/…` (or of one robot of its fleet).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    root: String,
    /// The namespace's root, where the learner's keys live also for a robot's keys.
    stack: String,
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
        let root = format!("timeless/{ns}");
        Ok(Self { stack: root.clone(), root })
    }

    /// The keys of robot `robot` of this namespace's fleet, `timeless/<ns>/robot/<robot>/…`:
    /// its plant, perception and controller live there; the learner's keys stay at the namespace.
    pub fn robot(&self, robot: u64) -> Self {
        Self { root: format!("{}/robot/{robot}", self.stack), stack: self.stack.clone() }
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

    /// The namespace's root, `timeless/<ns>` (a robot's keys live below it).
    pub fn stack_root(&self) -> &str {
        &self.stack
    }

    /// The key of table entry `suffix`: at the namespace for the learner's keys, else here.
    fn key(&self, suffix: &str) -> String {
        let per_robot = KEY_TABLE.iter().find(|e| e.suffix == suffix).is_none_or(|e| e.per_robot);
        format!("{}/{suffix}", if per_robot { &self.root } else { &self.stack })
    }

    /// The key of a table entry (what its method of [`Keys`] builds, untyped: for tools and
    /// checks that walk [`KEY_TABLE`]).
    pub fn of(&self, entry: &KeyEntry) -> String {
        self.key(entry.suffix)
    }

    /// A node's heartbeat.
    pub fn heartbeat(&self, node: &str) -> Topic<Heartbeat> {
        Topic::new(format!("{}/heartbeat/{node}", self.root))
    }
    /// Every heartbeat of the namespace and of its fleet's robots.
    pub fn heartbeat_fleet(&self) -> Topic<Heartbeat> {
        Topic::new(format!("{}/**/heartbeat/*", self.stack))
    }
    /// The node name of a heartbeat key of this namespace or of one of its robots
    /// (`robot/<i>/<node>`, as [`Self::robot_node`] names it).
    pub fn fleet_node_of_heartbeat(&self, key: &str) -> Option<String> {
        self.fleet_node(key, "heartbeat")
    }
    /// A node's liveliness token.
    pub fn alive(&self, node: &str) -> String {
        format!("{}/alive/{node}", self.root)
    }
    /// Every liveliness token of the namespace and of its fleet's robots.
    pub fn alive_fleet(&self) -> String {
        format!("{}/**/alive/*", self.stack)
    }
    /// The node name of a liveliness key of this namespace or of one of its robots.
    pub fn fleet_node_of(&self, alive_key: &str) -> Option<String> {
        self.fleet_node(alive_key, "alive")
    }
    fn fleet_node(&self, key: &str, kind: &str) -> Option<String> {
        let rest = key.strip_prefix(&self.stack)?.strip_prefix('/')?;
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
        format!("{}/**", self.stack)
    }
}
