//! One node to start, and the one place that knows which flags each kind of node gets from a
//! run: the run's connection, namespace and clock for all of them, the learner's output folder
//! (and `--resume` on a restart), the nodes it waits for, and viz's recording.

use std::path::{Path, PathBuf};

use timeless_node::Clock;

/// When a node that died (or got stuck) is started again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Restart {
    /// Never: the launcher stops everything and exits non-zero.
    Never,
    /// After a failure, up to a count.
    OnFailure(u32),
}

impl Restart {
    /// How many restarts the policy allows.
    pub fn budget(self) -> u32 {
        match self {
            Self::Never => 0,
            Self::OnFailure(max) => max,
        }
    }
}

/// One node to start.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeSpec {
    /// `plant`, `perception`, `controller`, `learner` or `viz`; a fleet's robot nodes are
    /// `robot/<i>/plant` and so on.
    pub name: String,
    /// Which node program it is (`plant` for `robot/2/plant`): the binary is `timeless-<kind>`.
    pub kind: String,
    /// Flags (`key = v` becomes `--key=v`).
    pub flags: Vec<(String, String)>,
    /// `command = "…"` or `["…", "arg", …]`: the program to run instead of `timeless-<name>`
    /// (any language, as long as it keeps the node's contract); the flags follow its arguments.
    pub command: Option<Vec<String>>,
    /// Restart policy.
    pub restart: Restart,
}

/// What a run gives every node it starts.
#[derive(Debug, Clone, PartialEq)]
pub struct RunFlags {
    /// The router's endpoint (embedded or `--connect`).
    pub endpoint: String,
    /// The namespace.
    pub ns: String,
    /// The clock.
    pub clock: Clock,
    /// Direct links between the nodes: each listens here (an ephemeral loopback port).
    pub peer_listen: Option<String>,
    /// The run folder.
    pub run_dir: PathBuf,
    /// Rerun targets given on the command line, after the launch file's.
    pub rerun: Vec<String>,
    /// The nodes the learner waits for before its first episode (every other node).
    pub wait_for: Vec<String>,
}

impl NodeSpec {
    /// Its Zenoh user (and session file) name: the name with `/` as `-` (`robot-2-plant`).
    pub fn user(&self) -> String {
        self.name.replace('/', "-")
    }

    /// Its log file in the run folder (a fleet's `robot/1/plant` logs to `robot-1-plant.log`).
    pub fn log_file(&self, run_dir: &Path) -> PathBuf {
        run_dir.join(format!("{}.log", self.user()))
    }

    /// The value of flag `key`, if the launch file set it.
    pub fn flag(&self, key: &str) -> Option<&str> {
        self.flags.iter().find(|(k, _)| k == key).map(|(_, v)| v.as_str())
    }

    /// Sets flag `key` to `value`, replacing the launch file's.
    pub fn set_flag(&mut self, key: &str, value: impl Into<String>) {
        self.flags.retain(|(k, _)| k != key);
        self.flags.push((key.into(), value.into()));
    }

    /// The program and the arguments before the flags: `timeless-<kind>` in `bin_dir`, or the
    /// launch file's command.
    pub fn program(&self, bin_dir: &Path) -> (PathBuf, Vec<String>) {
        match &self.command {
            Some(words) => (PathBuf::from(&words[0]), words[1..].to_vec()),
            None => (bin_dir.join(self.binary()), Vec::new()),
        }
    }

    /// The workspace binary this node runs (when the launch file names no command).
    pub fn binary(&self) -> String {
        format!("timeless-{}", self.kind)
    }

    /// Every flag of this node in a run, as `(key, value)` (an empty value is a bare flag):
    /// the run's, the launch file's, then those its kind needs; `restarted` after a death.
    pub fn run_flags(&self, run: &RunFlags, zenoh_config: Option<&Path>, restarted: bool) -> Vec<(String, String)> {
        let mut flags = vec![
            ("connect".to_string(), run.endpoint.clone()),
            ("ns".to_string(), run.ns.clone()),
            ("clock".to_string(), run.clock.name().to_string()),
        ];
        if let Some(listen) = run.peer_listen.as_ref().filter(|_| self.flag("mode").is_none()) {
            flags.push(("mode".into(), "peer".into()));
            flags.push(("listen".into(), listen.clone()));
        }
        if let Some(config) = zenoh_config {
            flags.push(("zenoh-config".into(), config.display().to_string()));
        }
        flags.extend(self.flags.iter().cloned());
        match self.kind.as_str() {
            "learner" => {
                flags.push(("wait-for".into(), run.wait_for.join(",")));
                flags.push(("out".into(), run.run_dir.join("learner").display().to_string()));
                if restarted {
                    flags.push(("resume".into(), String::new()));
                }
            }
            "viz" => {
                flags.extend(run.rerun.iter().map(|t| ("rerun".to_string(), t.clone())));
                // The launcher's default: the run's recording next to its logs, also when streaming live.
                if !flags.iter().any(|(k, v)| k == "rerun" && v.starts_with("save=")) {
                    flags.push(("rerun".into(), format!("save={}", run.run_dir.join("run.rrd").display())));
                }
                let recording = run.run_dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                flags.push(("recording".into(), recording));
            }
            _ => {}
        }
        flags
    }

    /// [`NodeSpec::run_flags`] as arguments: `--key=value` (a negative number is a value, not
    /// a flag), or `--key` for a bare flag.
    pub fn args(&self, run: &RunFlags, zenoh_config: Option<&Path>, restarted: bool) -> Vec<String> {
        let flags = self.run_flags(run, zenoh_config, restarted);
        flags.into_iter().map(|(k, v)| if v.is_empty() { format!("--{k}") } else { format!("--{k}={v}") }).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node(kind: &str) -> NodeSpec {
        NodeSpec {
            name: kind.into(),
            kind: kind.into(),
            flags: vec![("seed".into(), "-3".into())],
            command: None,
            restart: Restart::OnFailure(3),
        }
    }

    fn run() -> RunFlags {
        RunFlags {
            endpoint: "tcp/127.0.0.1:7000".into(),
            ns: "t".into(),
            clock: Clock::Sim,
            peer_listen: Some("tcp/127.0.0.1:0".into()),
            run_dir: PathBuf::from("/runs/t-1"),
            rerun: vec!["spawn".into()],
            wait_for: vec!["plant".into(), "viz".into()],
        }
    }

    #[test]
    fn every_node_gets_the_run_then_its_own_flags_and_only_the_learner_resumes() {
        let plant = node("plant").args(&run(), Some(Path::new("/s/plant.json5")), true);
        assert_eq!(
            plant,
            [
                "--connect=tcp/127.0.0.1:7000",
                "--ns=t",
                "--clock=sim",
                "--mode=peer",
                "--listen=tcp/127.0.0.1:0",
                "--zenoh-config=/s/plant.json5",
                "--seed=-3"
            ]
        );
        let learner = node("learner").args(&run(), None, true);
        assert_eq!(&learner[5..], ["--seed=-3", "--wait-for=plant,viz", "--out=/runs/t-1/learner", "--resume"]);
        assert!(!node("learner").args(&run(), None, false).contains(&"--resume".to_string()));
    }

    #[test]
    fn viz_saves_next_to_the_logs_unless_told_where_and_a_mode_flag_keeps_its_links() {
        let viz = node("viz").args(&run(), None, false);
        assert_eq!(&viz[viz.len() - 3..], ["--rerun=spawn", "--rerun=save=/runs/t-1/run.rrd", "--recording=t-1"]);
        let mut own = node("viz");
        own.set_flag("rerun", "save=/elsewhere.rrd");
        own.set_flag("mode", "client");
        let args = own.args(&run(), None, false);
        assert!(!args.iter().any(|a| a.contains("run.rrd") || a == "--mode=peer"), "{args:?}");
    }
}
