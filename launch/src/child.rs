//! The nodes' processes: start one, forward its output (prefixed with its name) to the
//! terminal and its log file, and report its exit as soon as it happens (not when its pipes
//! close: a helper process of a node that outlives it must not hide the death). Every node
//! runs in a process group of its own, signalled as a whole and killed as a whole once its
//! main process has exited: nothing a node started survives it.

use std::path::Path;
use std::process::Stdio;

use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::process::Command;
use tokio::sync::mpsc;
use tokio::task::JoinSet;

use crate::machine::{LaunchIn, Sig};
use crate::node::NodeSpec;

/// The running children's exits and output forwarders.
pub struct Children {
    exits: mpsc::UnboundedSender<LaunchIn>,
    forwarders: JoinSet<()>,
}

impl Children {
    /// Children whose exits arrive on `exits`.
    pub fn new(exits: mpsc::UnboundedSender<LaunchIn>) -> Self {
        Self { exits, forwarders: JoinSet::new() }
    }

    /// Starts `node` as `program pre_args… args…`; returns its Spawned (or SpawnFailed) event.
    pub fn spawn(&mut self, node: &NodeSpec, bin_dir: &Path, args: Vec<String>, log: &Path) -> LaunchIn {
        let (program, pre_args) = node.program(bin_dir);
        let mut cmd = Command::new(&program);
        cmd.args(pre_args).args(args);
        cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).stdin(Stdio::null()).kill_on_drop(true);
        // Its own process group (pgid = its pid): the launcher signals the whole group.
        cmd.process_group(0);
        // SAFETY: prctl in the forked child before exec; it only sets the parent-death signal,
        // so no child outlives a launcher that is killed.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        let name = node.name.clone();
        let mut child = match cmd.spawn() {
            Ok(child) => child,
            Err(e) => {
                let why = format!("starting {} (the {name} node): {e}", program.display());
                return LaunchIn::SpawnFailed { node: name, why };
            }
        };
        let pid = child.id().unwrap_or(0);
        let file = std::fs::OpenOptions::new().create(true).append(true).open(log).ok().map(tokio::fs::File::from_std);
        let file = std::sync::Arc::new(tokio::sync::Mutex::new(file));
        let stdout = child.stdout.take().map(|s| Box::new(s) as Box<dyn tokio::io::AsyncRead + Unpin + Send>);
        let stderr = child.stderr.take().map(|s| Box::new(s) as Box<dyn tokio::io::AsyncRead + Unpin + Send>);
        for (stream, to_stdout) in [(stdout, true), (stderr, false)] {
            let Some(stream) = stream else { continue };
            let (name, file) = (name.clone(), file.clone());
            self.forwarders.spawn(async move {
                let mut lines = BufReader::new(stream).lines();
                while let Ok(Some(line)) = lines.next_line().await {
                    if to_stdout {
                        println!("[{name}] {line}");
                    } else {
                        eprintln!("[{name}] {line}");
                    }
                    if let Some(f) = file.lock().await.as_mut() {
                        let _ = f.write_all(format!("{line}\n").as_bytes()).await;
                    }
                }
            });
        }
        let exits = self.exits.clone();
        let node = name.clone();
        tokio::spawn(async move {
            let code = child.wait().await.ok().and_then(|s| s.code());
            // Whatever it left behind (a worker, a shell's background job holding its pipes) goes
            // with it, before a restart starts the next one.
            signal_group(pid, libc::SIGKILL);
            let _ = exits.send(LaunchIn::Exited { node, code });
        });
        LaunchIn::Spawned { node: name, pid }
    }

    /// Waits up to `within` for the children's last output lines.
    pub async fn flush(mut self, within: std::time::Duration) {
        let _ = tokio::time::timeout(within, async { while self.forwarders.join_next().await.is_some() {} }).await;
        self.forwarders.abort_all();
    }
}

/// Sends `signal` to the process group of node process `pid` (its pid is its group's id).
pub fn signal(pid: u32, signal: Sig) {
    let sig = match signal {
        Sig::Term => libc::SIGTERM,
        Sig::Kill => libc::SIGKILL,
    };
    signal_group(pid, sig);
}

fn signal_group(pid: u32, sig: i32) {
    if pid == 0 {
        return;
    }
    // SAFETY: kill(2) on the group of a child this launcher started; no memory is touched.
    unsafe { libc::kill(-(pid as i32), sig) };
}
