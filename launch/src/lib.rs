//! timeless-launch: starts a whole stack from a launch file around an embedded Zenoh router,
//! supervises it (restarts dead and stuck nodes), and stops it within 2 s. The launch-file
//! schema ([`LaunchSpec`]) is public so tests and experiments write launch files through it.

pub mod certs;
mod child;
pub mod file;
mod refusals;
pub mod secrets;
mod stuck;
mod supervise;

pub use file::{Clock, LaunchFile, LaunchSpec, Links, NodeSpec, Restart, VizSetting};

use std::path::PathBuf;

use clap::Parser;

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
    /// robot computer; in a fleet `robot/1/plant`, `robot/1` for robot 1's three nodes, or
    /// `robots` for every robot's). The others run elsewhere against the same router
    /// (`--connect`), and the launcher still waits for all of them; without the learner it ends
    /// when its own nodes have exited cleanly after the learner's shutdown.
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
    /// Folder of the node binaries (default: next to this executable).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Credentials made by `timeless-launch secrets DIR`, shared with the other machine and
    /// the external router (needed with `auth = true` and `--connect`); without it the launcher
    /// makes fresh ones for the run in runs/<run>/secrets/.
    #[arg(long)]
    pub secrets: Option<PathBuf>,
    /// Turn Zenoh authentication off for this run (the launch file's `auth = false`).
    #[arg(long)]
    pub no_auth: bool,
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

fn make_secrets(
    dir: &std::path::Path,
    listen: &[String],
    tls: bool,
    host: &[String],
    fleet: Option<u64>,
) -> anyhow::Result<()> {
    let mut users: Vec<String> = secrets::DEFAULT_USERS.map(String::from).to_vec();
    for i in 0..fleet.unwrap_or(0) {
        users.extend(["plant", "perception", "controller"].map(|n| format!("robot-{i}-{n}")));
    }
    let mut secrets = secrets::Secrets::generate(dir, &users.iter().map(String::as_str).collect::<Vec<_>>())?;
    let mut hosts = certs::tls_hosts(listen);
    hosts.extend(host.iter().cloned());
    if tls || !hosts.is_empty() {
        let made = certs::StackCertificates::generate(dir, &hosts)?;
        eprintln!("[launch] wrote {}, {} and {}", made.ca.display(), made.certificate.display(), made.key.display());
        secrets.tls = Some(made);
    }
    let router = secrets::Secrets::write_private(dir, "router.json5", &secrets.router_json5(listen)?)?;
    let probe = secrets.write_session("probe", false, dir)?;
    eprintln!(
        "[launch] wrote {}, {} and {}",
        dir.join(secrets::DICTIONARY).display(),
        router.display(),
        probe.display()
    );
    Ok(())
}

/// Runs the launcher; returns its exit code (2 for bad input, naming the field).
pub async fn main(cli: Cli) -> std::process::ExitCode {
    let result = match &cli.command {
        Some(Command::Secrets { dir, listen, tls, host, fleet }) => {
            make_secrets(dir, listen, *tls, host, *fleet).map(|()| std::process::ExitCode::SUCCESS)
        }
        None => supervise::run(cli).await,
    };
    match result {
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
