//! `timeless-launch`: starts every node of a launch file as a child process around an embedded
//! Zenoh router on loopback, waits for their liveliness tokens, runs the experiment, prefixes
//! each child's log lines with its name and stops everything on Ctrl-C, SIGTERM or a death.

mod file;
mod supervise;

use std::path::PathBuf;
use std::process::ExitCode;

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
    /// Override the clock of the launch file: `wall` or `sim`.
    #[arg(long)]
    pub clock: Option<String>,
    /// Override the learner's episode count.
    #[arg(long)]
    pub episodes: Option<u64>,
    /// Folder that receives runs/<name>-<timestamp>/.
    #[arg(long, default_value = "runs")]
    pub runs_dir: PathBuf,
    /// Folder of the node binaries (default: next to this executable).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
}

#[tokio::main]
async fn main() -> ExitCode {
    let cli = Cli::parse();
    match supervise::run(cli).await {
        Ok(code) => code,
        Err(err) => {
            let text = format!("{err:#}");
            eprintln!("error: {text}");
            if text.contains("invalid value") {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
