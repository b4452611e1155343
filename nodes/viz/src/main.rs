//! `timeless-viz`: records the stack to Rerun (an .rrd, a live viewer, or both).

use clap::Parser;

/// Records every run to Rerun and streams it live; never slows the stack.
#[derive(Debug, Parser)]
#[command(name = "timeless-viz", version, about)]
struct Cli {
    #[command(flatten)]
    config: timeless_viz::VizConfig,
}

fn main() -> std::process::ExitCode {
    timeless_node::init_logging();
    let cli = Cli::parse();
    timeless_node::exit_code(timeless_viz::run(cli.config))
}
