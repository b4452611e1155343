//! `timeless-launch`: starts every node of a launch file as a child process around an embedded
//! Zenoh router on loopback, waits for their liveliness tokens, supervises them (a dead or a
//! stuck node is restarted by its policy), prefixes each child's log lines with its name and
//! stops everything on Ctrl-C, SIGTERM or a death.

use clap::Parser;

fn main() -> std::process::ExitCode {
    // Before the runtime's threads: the router and every node started here run on it.
    timeless_node::use_stack_runtime();
    let cli = timeless_launch::Cli::parse();
    match tokio::runtime::Builder::new_multi_thread().enable_all().build() {
        Ok(runtime) => runtime.block_on(timeless_launch::main(cli)),
        Err(e) => {
            eprintln!("[launch] starting the async runtime: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
