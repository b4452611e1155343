//! Flags every node takes (Zenoh examples' `CommonArgs`).

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use serde::{Deserialize, Serialize};
use timeless_core::names::Named;
use timeless_msgs::ClockMode;

use crate::config::{Mode, SessionConfig};

/// Which clock the stack runs on, as flags and launch files spell it (`wall`, `sim`); the wire
/// has its own spelling ([`ClockMode`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Clock {
    /// Real time: latency and intervals come from the processes.
    #[default]
    Wall,
    /// The plant is the clock; lockstep, deterministic for a seed.
    Sim,
}

impl Clock {
    /// The flag spelling (clap's, which serde's matches).
    pub fn name(self) -> &'static str {
        match self {
            Self::Wall => "wall",
            Self::Sim => "sim",
        }
    }
}

impl From<Clock> for ClockMode {
    fn from(c: Clock) -> Self {
        match c {
            Clock::Wall => ClockMode::WallClock,
            Clock::Sim => ClockMode::SimTime,
        }
    }
}

/// A clap parser for an enum of core's named values ([`Named`]): `--help` and errors list
/// every name, and an alias is accepted.
pub fn named<T: Named + Send + Sync>() -> impl clap::builder::TypedValueParser<Value = T> {
    use clap::builder::TypedValueParser;
    let values =
        T::ALL.iter().map(|v| clap::builder::PossibleValue::new(v.name()).aliases(v.aliases().iter().copied()));
    clap::builder::PossibleValuesParser::new(values).map(|s| T::from_name(&s).expect("a possible value"))
}

/// Connection, namespace and clock flags shared by every node.
#[derive(Debug, Clone, Args)]
pub struct CommonArgs {
    /// Zenoh endpoints to connect to (the launcher's embedded router by default).
    #[arg(long, default_value = "tcp/127.0.0.1:7447", value_delimiter = ',')]
    pub connect: Vec<String>,
    /// Zenoh endpoints to listen on (none by default: nothing listens unless asked).
    #[arg(long, value_delimiter = ',')]
    pub listen: Vec<String>,
    /// Zenoh mode: `client` (through the router) or `peer` (direct links).
    #[arg(long, value_enum, default_value = "client")]
    pub mode: Mode,
    /// A Zenoh configuration file (JSON5); the ZENOH_CONFIG environment variable also works.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// Namespace: every key lives under timeless/<ns>/.
    #[arg(long, default_value = "default")]
    pub ns: String,
    /// This node belongs to robot <ROBOT> of the namespace's fleet: its keys live under
    /// timeless/<ns>/robot/<ROBOT>/ (the learner's policy stays at timeless/<ns>/), and its random
    /// streams (x0, intervals, exploration) are that robot's. Unset: the stack's one robot.
    #[arg(long)]
    pub robot: Option<u64>,
    /// Clock: `wall` (real time) or `sim` (the plant is the clock, lockstep).
    #[arg(long, value_enum, default_value = "wall")]
    pub clock: Clock,
    /// Scheduling niceness of every thread of the node (-20 … 19; below 0 needs root or
    /// CAP_SYS_NICE, and is skipped with a warning otherwise).
    #[arg(long, allow_negative_numbers = true, value_parser = clap::value_parser!(i32).range(-20..=19))]
    pub nice: Option<i32>,
    /// Real-time priority (SCHED_FIFO, 1 … 99) for every thread of the node: the control path
    /// then preempts everything else on the machine. Needs root or CAP_SYS_NICE; skipped with a
    /// warning otherwise.
    #[arg(long, value_parser = clap::value_parser!(i32).range(1..=99))]
    pub rt_priority: Option<i32>,
}

impl CommonArgs {
    /// The seed this node's random streams draw from: `seed` itself, or fleet robot i's
    /// (`seeds::robot_seed`), so each robot draws its own x0, intervals and exploration.
    pub fn robot_seed(&self, seed: u64) -> u64 {
        timeless_core::sim::seeds::robot_seed(seed, self.robot.unwrap_or(0))
    }

    /// The session these flags describe.
    pub fn session(&self) -> SessionConfig {
        SessionConfig {
            mode: self.mode,
            connect: self.connect.clone(),
            listen: self.listen.clone(),
            file: self.zenoh_config.clone(),
            batching: true,
        }
    }
}
