//! timeless-launch: starts a whole stack from a launch file around an embedded Zenoh router,
//! supervises it (restarts dead and stuck nodes), and stops it within 2 s. The launch-file
//! schema ([`LaunchSpec`]) is public so tests and experiments write launch files through it.

mod child;
pub mod file;
mod stuck;
mod supervise;

pub use file::{Clock, LaunchFile, LaunchSpec, Links, NodeSpec, Restart, VizSetting};

use std::path::PathBuf;

use clap::Parser;

/// Starts a whole timeless stack from a launch file.
#[derive(Debug, Parser)]
#[command(name = "timeless-launch", version, about)]
pub struct Cli {
    /// The launch file (TOML), e.g. launch/lqr.toml.
    pub file: PathBuf,
    /// Use an external Zenoh router (e.g. tcp/10.0.0.2:7447) instead of the embedded one.
    #[arg(long)]
    pub connect: Option<String>,
    /// Override the namespace of the launch file.
    #[arg(long)]
    pub ns: Option<String>,
    /// Override the clock of the launch file.
    #[arg(long, value_enum)]
    pub clock: Option<Clock>,
    /// Override how the nodes reach each other: `peer` (direct loopback links) or `router`.
    #[arg(long, value_enum)]
    pub links: Option<Links>,
    /// Also send the recording to a Rerun target, repeatable: `connect=rerun+http://127.0.0.1:9876/proxy`
    /// (a running viewer), `spawn`, or `save=PATH` (instead of runs/<run>/run.rrd).
    #[arg(long)]
    pub rerun: Vec<String>,
    /// Leave the viz node (the Rerun recording) out.
    #[arg(long)]
    pub no_viz: bool,
    /// Override the learner's episode count.
    #[arg(long)]
    pub episodes: Option<u64>,
    /// Folder that receives runs/<name>-<timestamp>/.
    #[arg(long, default_value = "runs")]
    pub runs_dir: PathBuf,
    /// Start only these nodes of the launch file, comma separated (e.g. `plant,perception` on the
    /// robot computer). The others run elsewhere against the same router (`--connect`), and the
    /// launcher still waits for all of them; without the learner it ends when its own nodes
    /// have exited cleanly after the learner's shutdown.
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
    /// Folder of the node binaries (default: next to this executable).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
}

/// Runs the launcher; returns its exit code (2 for bad input, naming the field).
pub async fn main(cli: Cli) -> std::process::ExitCode {
    match supervise::run(cli).await {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            if timeless_node::is_usage(&err) {
                std::process::ExitCode::from(2)
            } else {
                std::process::ExitCode::FAILURE
            }
        }
    }
}
