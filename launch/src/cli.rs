//! The launcher's command line: a run of a launch file, or `secrets DIR`.

use std::path::PathBuf;

use clap::Parser;

use crate::file::Overrides;

/// Starts a whole timeless stack from a launch file.
#[derive(Debug, Parser)]
#[command(name = "timeless-launch", version, about, args_conflicts_with_subcommands = true)]
pub struct Cli {
    /// Instead of a run: make credentials to share (`secrets DIR`).
    #[command(subcommand)]
    pub command: Option<Command>,
    /// The launch file (TOML), e.g. launch/lqr.toml.
    #[arg(required = true)]
    pub file: Option<PathBuf>,
    /// Use an external Zenoh router (e.g. tcp/10.0.0.2:7447) instead of the embedded one.
    #[arg(long)]
    pub connect: Option<String>,
    /// What the command line changes in the launch file.
    #[command(flatten)]
    pub overrides: Overrides,
    /// Also send the recording to a Rerun target, repeatable: `connect=rerun+http://127.0.0.1:9876/proxy`
    /// (a running viewer), `spawn`, or `save=PATH` (instead of runs/<run>/run.rrd).
    #[arg(long)]
    pub rerun: Vec<String>,
    /// Folder that receives runs/<name>-<timestamp>/.
    #[arg(long, default_value = "runs")]
    pub runs_dir: PathBuf,
    /// Folder of the node binaries (default: next to this executable).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Credentials made by `timeless-launch secrets DIR`, shared with the other machine and
    /// the external router (needed with `auth = true` and `--connect`); without it the launcher
    /// makes fresh ones for the run in runs/<run>/secrets/.
    #[arg(long)]
    pub secrets: Option<PathBuf>,
}

/// Subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Makes credentials (and TLS certificates) to share between machines and their router.
    ///
    /// Writes DIR/dictionary
    /// (`user:password` for router, launch, plant, perception, controller, learner, viz and
    /// probe; mode 0600), DIR/router.json5 for zenohd (`zenohd -c DIR/router.json5`) and
    /// DIR/probe.json5 for a viewer or a tool (`ZENOH_CONFIG=DIR/probe.json5`). Copy DIR to the
    /// same path on every machine and pass `--secrets DIR` to each launcher.
    Secrets {
        /// The folder to write (created with mode 0700).
        dir: PathBuf,
        /// The router's listen endpoints written into DIR/router.json5 (e.g.
        /// tcp/10.0.0.1:7447, the robot's address on the link); else give zenohd `-l`.
        #[arg(long, value_delimiter = ',')]
        listen: Vec<String>,
        /// Also make TLS certificates (DIR/ca.pem, DIR/stack.pem, DIR/stack-key.pem) for the
        /// hosts of the `tls/` listen endpoints and loopback; implied by a `tls/` endpoint.
        #[arg(long)]
        tls: bool,
        /// More host names or addresses the TLS certificate is valid for (comma separated).
        #[arg(long, value_delimiter = ',')]
        host: Vec<String>,
        /// Also make users for a fleet of this many robots (robot-<i>-plant, -perception,
        /// -controller), for a launch file with `fleet = N`.
        #[arg(long)]
        fleet: Option<u64>,
    },
}
