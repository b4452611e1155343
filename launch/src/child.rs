//! One node's child process: start it, forward its output, restart it by its policy.

use std::path::PathBuf;
use std::process::Stdio;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{Context, Result};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::process::{Child, Command};
use tokio::sync::mpsc;

use crate::file::{NodeSpec, Restart};

/// What a child's supervisor reports.
#[derive(Debug)]
pub enum Exit {
    /// The learner finished the experiment.
    Done,
    /// A node other than the learner exited cleanly (it got the learner's Shutdown).
    Finished {
        /// Its name.
        node: String,
    },
    /// A node died for good.
    Failed {
        /// Its name.
        node: String,
        /// Its exit code (`None`: killed by a signal).
        code: Option<i32>,
    },
}

/// Starts one node, forwards its output, restarts it per its policy.
pub struct Supervisor {
    /// The node.
    pub node: NodeSpec,
    /// Flags every node gets (connect, ns, clock).
    pub common: Vec<(String, String)>,
    /// Where the binaries are.
    pub bin_dir: PathBuf,
    /// The run folder.
    pub run_dir: PathBuf,
    /// Reports deaths and the end.
    pub exit_tx: mpsc::UnboundedSender<Exit>,
    /// Reports each new pid (`None` when the node has exited).
    pub pid_tx: mpsc::UnboundedSender<(String, Option<u32>)>,
    /// Set once the stack is stopping: no more restarts.
    pub stopping: Arc<AtomicBool>,
}

impl Supervisor {
    fn spawn(&self, restarted: bool) -> Result<Child> {
        let name = &self.node.name;
        let mut cmd = match &self.node.command {
            Some(words) => {
                let mut cmd = Command::new(&words[0]);
                cmd.args(&words[1..]);
                cmd
            }
            None => Command::new(self.bin_dir.join(format!("timeless-{}", self.node.kind))),
        };
        let mut args: Vec<(String, String)> = self.common.clone();
        args.extend(self.node.flags.iter().cloned());
        if self.node.kind == "learner" {
            args.push(("out".into(), self.run_dir.join("learner").display().to_string()));
            if restarted {
                args.push(("resume".into(), String::new()));
            }
        }
        for (k, v) in &args {
            // `--key=value`: a negative number is a value, not a flag.
            cmd.arg(if v.is_empty() { format!("--{k}") } else { format!("--{k}={v}") });
        }
        cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).stdin(Stdio::null()).kill_on_drop(true);
        // SAFETY: prctl in the forked child before exec; it only sets the parent-death signal,
        // so no child outlives a launcher that is killed.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        let program = self.node.command.as_ref().map_or(format!("timeless-{}", self.node.kind), |w| w[0].clone());
        cmd.spawn().with_context(|| format!("starting {program} (the {name} node)"))
    }

    /// Runs the node until it finishes or fails for good.
    pub async fn supervise(self) {
        let name = self.node.name.clone();
        // A fleet's `robot/<i>/plant` logs to robot-<i>-plant.log, next to the others.
        let log_path = self.run_dir.join(format!("{}.log", name.replace('/', "-")));
        let mut restarts = 0u32;
        loop {
            let mut child = match self.spawn(restarts > 0) {
                Ok(c) => c,
                Err(e) => {
                    eprintln!("[launch] {e:#}");
                    let _ = self.exit_tx.send(Exit::Failed { node: name.clone(), code: None });
                    return;
                }
            };
            let _ = self.pid_tx.send((name.clone(), child.id()));
            let log = tokio::fs::OpenOptions::new().create(true).append(true).open(&log_path).await.ok();
            let log = Arc::new(tokio::sync::Mutex::new(log));
            let forward = |stream: Box<dyn tokio::io::AsyncRead + Unpin + Send>, to_stdout: bool| {
                let (name, log) = (name.clone(), log.clone());
                tokio::spawn(async move {
                    let mut lines = BufReader::new(stream).lines();
                    while let Ok(Some(line)) = lines.next_line().await {
                        if to_stdout {
                            println!("[{name}] {line}");
                        } else {
                            eprintln!("[{name}] {line}");
                        }
                        if let Some(f) = log.lock().await.as_mut() {
                            let _ = f.write_all(format!("{line}\n").as_bytes()).await;
                        }
                    }
                })
            };
            let out = forward(Box::new(child.stdout.take().expect("piped")), true);
            let err = forward(Box::new(child.stderr.take().expect("piped")), false);
            let status = child.wait().await;
            let _ = tokio::join!(out, err);
            let _ = self.pid_tx.send((name.clone(), None));
            let code = status.as_ref().ok().and_then(|s| s.code());
            if code == Some(0) {
                let _ = self.exit_tx.send(if name == "learner" {
                    Exit::Done
                } else {
                    Exit::Finished { node: name.clone() }
                });
                return;
            }
            match self.node.restart {
                _ if self.stopping.load(Ordering::SeqCst) => return,
                // Exit code 2 is bad input: starting again cannot fix it.
                Restart::OnFailure(max) if restarts < max && code != Some(2) => {
                    restarts += 1;
                    eprintln!("[launch] {name} died ({code:?}); restart {restarts}/{max}");
                }
                _ => {
                    let _ = self.exit_tx.send(Exit::Failed { node: name.clone(), code });
                    return;
                }
            }
        }
    }
}
