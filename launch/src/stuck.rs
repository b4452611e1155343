//! Which nodes are alive but make no progress: judged from their heartbeats.

use std::collections::HashMap;

use timeless_msgs::Heartbeat;

/// A node whose heartbeat stopped for this long (SIGSTOP, a deadlock) is stuck.
pub const SILENCE: f64 = 0.7;

#[derive(Debug, Clone)]
struct Seen {
    pid: u32,
    at: f64,
    busy_ms: u64,
    max_busy_ms: Option<u64>,
}

/// The last heartbeat of each node's current process.
#[derive(Debug, Default)]
pub struct HeartbeatWatch {
    nodes: HashMap<String, Seen>,
}

impl HeartbeatWatch {
    /// Records a heartbeat received at launcher time `now`; only `pid`'s count (a process the
    /// launcher started for that node).
    pub fn beat(&mut self, now: f64, beat: &Heartbeat, pid: Option<u32>) {
        if pid == Some(beat.pid) {
            self.nodes.insert(
                beat.node.clone(),
                Seen { pid: beat.pid, at: now, busy_ms: beat.busy_ms, max_busy_ms: beat.max_busy_ms },
            );
        }
    }

    /// Stops watching a node (it exited, or is being restarted).
    pub fn forget(&mut self, node: &str) {
        self.nodes.remove(node);
    }

    /// The nodes that are stuck at `now`, with their pid and why; `alive` says whether a pid runs.
    /// A silent node is stuck only if another node's heartbeat came SILENCE after its last one:
    /// when every heartbeat is late at once, the launcher itself (or the machine) stalled, and
    /// killing every node for it would turn a load spike into a failed run (seen: four nodes
    /// "stuck" together while tests loaded both cores).
    pub fn stuck(&self, now: f64, alive: impl Fn(u32) -> bool) -> Vec<(String, u32, String)> {
        let mut out = Vec::new();
        let newest = self.nodes.values().map(|s| s.at).fold(f64::NEG_INFINITY, f64::max);
        for (node, seen) in &self.nodes {
            if !alive(seen.pid) {
                continue;
            }
            let silent = now - seen.at;
            if silent > SILENCE && newest - seen.at > SILENCE {
                out.push((node.clone(), seen.pid, format!("no heartbeat for {:.0} ms", silent * 1e3)));
            } else if let Some(limit) = seen.max_busy_ms.filter(|&l| seen.busy_ms > l) {
                out.push((
                    node.clone(),
                    seen.pid,
                    format!("busy in one event for {} ms (limit {limit})", seen.busy_ms),
                ));
            }
        }
        out.sort();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use timeless_msgs::Header;

    fn beat(node: &str, pid: u32, busy_ms: u64, max_busy_ms: Option<u64>) -> Heartbeat {
        Heartbeat {
            header: Header::new(0, 0.0),
            node: node.into(),
            pid,
            handled: 0,
            queued: 0,
            malformed: 0,
            rejected: 0,
            busy_ms,
            max_busy_ms,
            work_us: 0,
        }
    }

    #[test]
    fn silence_and_long_events_are_stuck_other_processes_and_dead_ones_are_not() {
        let mut w = HeartbeatWatch::default();
        w.beat(0.0, &beat("plant", 10, 0, Some(1000)), Some(10));
        w.beat(0.0, &beat("learner", 11, 50_000, None), Some(11));
        w.beat(0.0, &beat("controller", 99, 0, Some(1000)), Some(12));
        assert!(w.stuck(0.5, |_| true).is_empty(), "a long-training learner is not stuck; a foreign pid is ignored");
        assert!(w.stuck(1.0, |_| true).is_empty(), "every heartbeat late at once: the launcher stalled, not the nodes");
        w.beat(0.9, &beat("viz", 13, 0, None), Some(13));
        let stuck = w.stuck(1.0, |_| true);
        assert_eq!(stuck.iter().map(|s| s.0.as_str()).collect::<Vec<_>>(), vec!["learner", "plant"]);
        assert!(w.stuck(1.0, |pid| pid != 10).iter().all(|s| s.0 != "plant"), "an exited process is not stuck");
        w.beat(1.0, &beat("plant", 10, 1500, Some(1000)), Some(10));
        assert!(w.stuck(1.1, |_| true).iter().any(|s| s.0 == "plant" && s.2.contains("busy")));
        w.forget("plant");
        assert!(w.stuck(5.0, |_| true).iter().all(|s| s.0 != "plant"));
    }
}
