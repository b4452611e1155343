//! `timeless-launch`: starts every node of a launch file as a child process around an embedded
//! Zenoh router on loopback, waits for their liveliness tokens, supervises them (a dead or a
//! stuck node is restarted by its policy), prefixes each child's log lines with its name and
//! stops everything on Ctrl-C, SIGTERM or a death.

use clap::Parser;

#[tokio::main]
async fn main() -> std::process::ExitCode {
    timeless_launch::main(timeless_launch::Cli::parse()).await
}
