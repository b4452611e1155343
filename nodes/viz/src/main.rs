//! `timeless-viz`: records the stack to Rerun (an .rrd, a live viewer, or both).

use std::path::PathBuf;

use clap::{Parser, Subcommand};

/// Records every run to Rerun and streams it live; never slows the stack.
#[derive(Debug, Parser)]
#[command(name = "timeless-viz", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    config: timeless_viz::VizConfig,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Record the cost curves of an experiment's results.json (what `timeless-exp --rrd` calls).
    FromResults {
        /// The results.json to read.
        results: PathBuf,
        /// Where the recording goes (as for the node): save=PATH, connect=URL or spawn.
        #[arg(long, default_value = "save=curves.rrd")]
        rerun: Vec<timeless_viz::Target>,
    },
}

fn main() -> std::process::ExitCode {
    timeless_node::use_stack_runtime();
    timeless_node::init_logging();
    let cli = Cli::parse();
    let result = match &cli.command {
        Some(Command::FromResults { results, rerun }) => timeless_viz::record_results(results, rerun, "timeless-exp"),
        None => timeless_viz::run(cli.config),
    };
    timeless_node::exit_code(result)
}
