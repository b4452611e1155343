//! The launcher's logic: a synchronous machine over the nodes' processes, their liveliness and
//! their heartbeats (events and the time in, commands out, no I/O), unit-tested per transition
//! and run by the shell in `shell.rs`, as every node's machine is run by the node shell.
//!
//! It starts every local node, restarts one that dies (or is stuck) by its policy, and ends
//! the run when the learner finishes, a node dies past its budget, a node never comes up, or
//! on SIGINT/SIGTERM: SIGTERM to every child, SIGKILL to those still running 1.4 s later.

use std::collections::{BTreeMap, BTreeSet};

use timeless_msgs::Heartbeat;
use timeless_node::{Event, Machine};

use crate::node::Restart;
use crate::stuck::HeartbeatWatch;

/// Seconds every node of the launch file has to declare its liveliness token.
pub const START_TIMEOUT: f64 = 120.0;
/// How often stuck nodes are looked for.
const CHECK_EVERY: f64 = 0.1;
/// After a death, other deaths this close are reported with it (one often takes others along).
const GATHER: f64 = 0.3;
/// After the learner's end, the others get this long to exit on its Shutdown.
const SETTLE: f64 = 1.0;
/// After SIGTERM, this long before SIGKILL (so every node stops within 2 s).
const TERM_GRACE: f64 = 1.4;

/// What the shell tells the launcher's machine.
#[derive(Debug, Clone, PartialEq)]
pub enum LaunchIn {
    /// A node's process started.
    Spawned {
        /// The node.
        node: String,
        /// Its process id.
        pid: u32,
    },
    /// A node's process could not be started.
    SpawnFailed {
        /// The node.
        node: String,
        /// Why.
        why: String,
    },
    /// A node's process exited.
    Exited {
        /// The node.
        node: String,
        /// Its exit code (`None`: killed by a signal).
        code: Option<i32>,
    },
    /// A node's heartbeat, its `node` already the launcher's name for it (`robot/1/plant`).
    Heartbeat(Heartbeat),
    /// SIGINT or SIGTERM reached the launcher.
    Signal,
    /// A plant answered `plant/spec` with a spec no node can use (the launcher asked it when
    /// the plant came up): the plant is at fault, whichever node would die of it first.
    SpecInvalid {
        /// The plant node.
        node: String,
        /// What is wrong, naming the field.
        why: String,
    },
}

/// A process signal the machine asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sig {
    /// SIGTERM: stop.
    Term,
    /// SIGKILL: stop now.
    Kill,
}

/// What the launcher's machine asks the shell to do.
#[derive(Debug, Clone, PartialEq)]
pub enum LaunchOut {
    /// Start a node's process (`restarted`: after a death).
    Spawn {
        /// The node.
        node: String,
        /// Whether it ran before.
        restarted: bool,
    },
    /// Signal a node's process.
    Signal {
        /// The node.
        node: String,
        /// Its process id.
        pid: u32,
        /// Which signal.
        signal: Sig,
    },
    /// Ask plant `node` for its spec and check it (answered by a SpecInvalid if it is bad).
    CheckSpec {
        /// The plant node.
        node: String,
    },
    /// A line of the launcher's log (printed as `[launch] …`).
    Log(String),
    /// The run is over: the launcher exits with this code.
    Exit(u8),
}

/// What the launcher's machine needs to know about the run.
#[derive(Debug, Clone)]
pub struct LaunchPlan {
    /// The nodes this launcher starts, with their restart policies, in start order.
    pub local: Vec<(String, Restart)>,
    /// Every node of the launch file (also those another host starts), to wait for.
    pub expected: Vec<String>,
    /// The run folder, for the closing line.
    pub run_dir: String,
    /// Seconds to wait for every liveliness token.
    pub start_timeout: f64,
    /// The plant nodes (also another host's), whose spec is checked when they come up.
    pub plants: Vec<String>,
}

/// Why the run ended.
#[derive(Debug, Clone, PartialEq)]
enum Outcome {
    /// The learner finished (or, without a local learner, every local node did).
    Finished,
    /// A node died past its restart budget.
    Failed { node: String, code: Option<i32> },
    /// SIGINT or SIGTERM.
    Interrupted,
    /// Some node never declared its liveliness token.
    NeverUp(Vec<String>),
    /// A plant published a spec no node can use.
    BadSpec { node: String, why: String },
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Running,
    /// A node failed for good: other deaths until `until` are named with it.
    Gathering {
        until: f64,
    },
    /// The learner is done: the other nodes exit on its Shutdown until `until`.
    Settling {
        until: f64,
    },
    /// SIGTERM sent; SIGKILL at `kill_at`.
    Stopping {
        kill_at: f64,
    },
    Done,
}

/// The launcher's machine.
#[derive(Debug)]
pub struct LaunchMachine {
    plan: LaunchPlan,
    phase: Phase,
    outcome: Option<Outcome>,
    also_failed: Vec<(String, Option<i32>)>,
    pids: BTreeMap<String, u32>,
    restarts: BTreeMap<String, u32>,
    finished: BTreeSet<String>,
    up: BTreeSet<String>,
    all_up_once: bool,
    watch: HeartbeatWatch,
    started_at: f64,
    next_check: f64,
}

fn describe(code: Option<i32>) -> String {
    code.map_or("killed by a signal".into(), |c| format!("exit code {c}"))
}

impl LaunchMachine {
    /// A machine for `plan`; nothing runs until its Start.
    pub fn new(plan: LaunchPlan) -> Self {
        Self {
            plan,
            phase: Phase::Running,
            outcome: None,
            also_failed: Vec::new(),
            pids: BTreeMap::new(),
            restarts: BTreeMap::new(),
            finished: BTreeSet::new(),
            up: BTreeSet::new(),
            all_up_once: false,
            watch: HeartbeatWatch::default(),
            started_at: 0.0,
            next_check: 0.0,
        }
    }

    fn learner_here(&self) -> bool {
        self.plan.local.iter().any(|(n, _)| n == "learner")
    }

    fn budget(&self, node: &str) -> u32 {
        self.plan.local.iter().find(|(n, _)| n == node).map_or(0, |(_, r)| r.budget())
    }

    /// Ends the run for `outcome`: the first reason wins.
    fn conclude(&mut self, now: f64, outcome: Outcome, out: &mut Vec<LaunchOut>) {
        let phase = match &outcome {
            Outcome::Finished => Phase::Settling { until: now + SETTLE },
            Outcome::Failed { .. } => Phase::Gathering { until: now + GATHER },
            Outcome::Interrupted | Outcome::NeverUp(_) | Outcome::BadSpec { .. } => Phase::Running,
        };
        self.outcome.get_or_insert(outcome);
        match phase {
            Phase::Running => self.stop(now, out),
            _ if self.pids.is_empty() => self.finish(out),
            phase => self.phase = phase,
        }
    }

    /// SIGTERM to every running node.
    fn stop(&mut self, now: f64, out: &mut Vec<LaunchOut>) {
        for (node, &pid) in &self.pids {
            out.push(LaunchOut::Signal { node: node.clone(), pid, signal: Sig::Term });
        }
        self.phase = Phase::Stopping { kill_at: now + TERM_GRACE };
        if self.pids.is_empty() {
            self.finish(out);
        }
    }

    /// The closing lines and the exit code.
    fn finish(&mut self, out: &mut Vec<LaunchOut>) {
        self.phase = Phase::Done;
        let code = match self.outcome.take().unwrap_or(Outcome::Interrupted) {
            Outcome::Finished => {
                out.push(LaunchOut::Log(format!("done: {}", self.plan.run_dir)));
                0
            }
            Outcome::Failed { node, code } => {
                out.push(LaunchOut::Log(format!("node `{node}` died ({}); stopped the stack", describe(code))));
                for (other, c) in std::mem::take(&mut self.also_failed) {
                    out.push(LaunchOut::Log(format!("node `{other}` died too ({})", describe(c))));
                }
                if code == Some(2) {
                    2
                } else {
                    1
                }
            }
            Outcome::Interrupted => {
                out.push(LaunchOut::Log("stopped".into()));
                130
            }
            Outcome::NeverUp(missing) => {
                let why = format!(
                    "error: not every node came up within {:.0} s (no liveliness token from {})",
                    self.plan.start_timeout,
                    missing.join(", ")
                );
                out.push(LaunchOut::Log(why));
                1
            }
            Outcome::BadSpec { node, why } => {
                let line = format!(
                    "error: the plant `{node}` answers plant/spec with an invalid spec ({why}); stopped the stack"
                );
                out.push(LaunchOut::Log(line));
                for (other, c) in std::mem::take(&mut self.also_failed) {
                    out.push(LaunchOut::Log(format!("node `{other}` died of it ({})", describe(c))));
                }
                3
            }
        };
        out.push(LaunchOut::Exit(code));
    }

    fn exited(&mut self, now: f64, node: String, code: Option<i32>, out: &mut Vec<LaunchOut>) {
        self.pids.remove(&node);
        self.watch.forget(&node);
        match self.phase {
            Phase::Running => {}
            Phase::Gathering { .. } => {
                if code != Some(0) {
                    self.also_failed.push((node, code));
                }
                return;
            }
            Phase::Settling { .. } | Phase::Stopping { .. } => {
                if self.pids.is_empty() {
                    self.finish(out);
                }
                return;
            }
            Phase::Done => return,
        }
        if code == Some(0) {
            self.finished.insert(node.clone());
            let every_local = self.finished.len() == self.plan.local.len();
            if node == "learner" || (!self.learner_here() && every_local) {
                self.conclude(now, Outcome::Finished, out);
            }
            return;
        }
        let max = self.budget(&node);
        let restarts = self.restarts.entry(node.clone()).or_default();
        // Exit code 2 is bad input: starting again cannot fix it.
        if *restarts < max && code != Some(2) {
            *restarts += 1;
            out.push(LaunchOut::Log(format!("{node} died ({code:?}); restart {restarts}/{max}")));
            out.push(LaunchOut::Spawn { node, restarted: true });
        } else if node == "viz" {
            // The recorder is an observer: the run goes on without it.
            out.push(LaunchOut::Log(format!("viz failed for good ({code:?}); the run goes on without a recording")));
        } else {
            self.conclude(now, Outcome::Failed { node, code }, out);
        }
    }

    fn peer(&mut self, node: String, up: bool, out: &mut Vec<LaunchOut>) {
        if !self.plan.expected.contains(&node) {
            return;
        }
        if !up {
            out.push(LaunchOut::Log(format!("{node} lost its liveliness token")));
            self.up.remove(&node);
            return;
        }
        if self.plan.plants.contains(&node) && !self.up.contains(&node) {
            out.push(LaunchOut::CheckSpec { node: node.clone() });
        }
        if self.up.insert(node) && self.up.len() == self.plan.expected.len() && !self.all_up_once {
            self.all_up_once = true;
            out.push(LaunchOut::Log(format!("all {} nodes alive", self.up.len())));
        }
    }

    fn tick(&mut self, now: f64, out: &mut Vec<LaunchOut>) {
        match self.phase {
            Phase::Running if !self.all_up_once && now >= self.started_at + self.plan.start_timeout => {
                let missing = self.plan.expected.iter().filter(|n| !self.up.contains(*n)).cloned().collect();
                self.conclude(now, Outcome::NeverUp(missing), out);
            }
            Phase::Running if now >= self.next_check => {
                self.next_check = now + CHECK_EVERY;
                let pids = &self.pids;
                let stuck = self.watch.stuck(now, |pid| pids.values().any(|&p| p == pid));
                for (node, pid, why) in stuck {
                    out.push(LaunchOut::Log(format!("{node} is stuck ({why}): killing it for a restart")));
                    self.watch.forget(&node);
                    out.push(LaunchOut::Signal { node, pid, signal: Sig::Kill });
                }
            }
            Phase::Gathering { until } | Phase::Settling { until } if now >= until => self.stop(now, out),
            Phase::Stopping { kill_at } if now >= kill_at => {
                for (node, &pid) in &self.pids {
                    out.push(LaunchOut::Log(format!("{node} did not stop: SIGKILL")));
                    out.push(LaunchOut::Signal { node: node.clone(), pid, signal: Sig::Kill });
                }
                self.finish(out);
            }
            _ => {}
        }
    }
}

impl Machine for LaunchMachine {
    type In = LaunchIn;
    type Out = LaunchOut;

    fn handle(&mut self, now: f64, event: Event<LaunchIn>, out: &mut Vec<LaunchOut>) {
        match event {
            Event::Start => {
                self.started_at = now;
                self.next_check = now + CHECK_EVERY;
                for (node, _) in &self.plan.local {
                    out.push(LaunchOut::Spawn { node: node.clone(), restarted: false });
                }
            }
            Event::Peer { node, up } => self.peer(node, up, out),
            Event::Tick => self.tick(now, out),
            Event::Input(LaunchIn::Spawned { node, pid }) => {
                self.watch.forget(&node);
                self.pids.insert(node, pid);
            }
            Event::Input(LaunchIn::SpawnFailed { node, why }) => {
                out.push(LaunchOut::Log(why));
                // A program that cannot start will not start on a retry either.
                self.restarts.insert(node.clone(), self.budget(&node));
                self.exited(now, node, None, out);
            }
            Event::Input(LaunchIn::Exited { node, code }) => self.exited(now, node, code, out),
            Event::Input(LaunchIn::SpecInvalid { node, why }) => {
                if matches!(self.phase, Phase::Running | Phase::Gathering { .. }) {
                    // Deaths it caused before this answer (a node that read the spec first) are
                    // named with it, not blamed.
                    let (blamed, code) = match self.outcome.take() {
                        Some(Outcome::Failed { node, code }) => (Some(node), code),
                        other => {
                            self.outcome = other;
                            (None, None)
                        }
                    };
                    if let Some(blamed) = blamed {
                        self.also_failed.insert(0, (blamed, code));
                    }
                    self.outcome = Some(Outcome::BadSpec { node, why });
                    self.stop(now, out);
                }
            }
            Event::Input(LaunchIn::Heartbeat(beat)) => {
                let pid = self.pids.get(&beat.node).copied();
                self.watch.beat(now, &beat, pid);
            }
            Event::Input(LaunchIn::Signal) => match self.phase {
                Phase::Running => self.conclude(now, Outcome::Interrupted, out),
                Phase::Gathering { .. } | Phase::Settling { .. } => self.stop(now, out),
                Phase::Stopping { .. } | Phase::Done => {}
            },
        }
    }

    fn deadline(&self) -> Option<f64> {
        match self.phase {
            Phase::Running if !self.all_up_once => Some(self.next_check.min(self.started_at + self.plan.start_timeout)),
            Phase::Running => Some(self.next_check),
            Phase::Gathering { until } | Phase::Settling { until } => Some(until),
            Phase::Stopping { kill_at } => Some(kill_at),
            Phase::Done => None,
        }
    }

    fn finished(&self) -> bool {
        self.phase == Phase::Done
    }
}

#[cfg(test)]
#[path = "machine_tests.rs"]
mod tests;
