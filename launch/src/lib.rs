//! timeless-launch: starts a whole stack from a launch file around an embedded Zenoh router,
//! supervises it (restarts dead and stuck nodes), and stops it within 2 s. The launch-file
//! schema ([`LaunchSpec`]) is public so tests and experiments write launch files through it.
//!
//! The logic is a machine ([`LaunchMachine`], unit-tested per transition); `shell.rs` runs it
//! over tokio, `plan.rs` prepares a run (folder, credentials, router), `child.rs` starts and
//! forwards one node's process, `node.rs` knows each node's flags.

mod child;
mod cli;
pub mod file;
pub mod machine;
pub mod node;
mod plan;
mod refusals;
mod shell;
mod spec_check;
mod stuck;

pub use cli::{Cli, Command};
pub use file::{LaunchFile, LaunchSpec, Links, Overrides, VizSetting};
pub use machine::{LaunchIn, LaunchMachine, LaunchOut, LaunchPlan};
pub use node::{NodeSpec, Restart, RunFlags};
pub use timeless_node::Clock;

/// Runs the launcher; returns its exit code (2 for bad input, naming the field).
pub async fn main(cli: Cli) -> std::process::ExitCode {
    let result = match &cli.command {
        Some(Command::Secrets { dir, listen, tls, host, fleet }) => {
            timeless_node::credentials::make_shared(dir, listen, *tls, host, *fleet)
                .map(|()| std::process::ExitCode::SUCCESS)
        }
        None => shell::run(cli).await,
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
