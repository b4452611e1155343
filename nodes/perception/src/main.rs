//! `timeless-perception`: delivers plant samples on an inconsistent schedule.

use clap::Parser;

/// Samples the plant and delivers observations on an inconsistent schedule, after a latency.
#[derive(Debug, Parser)]
#[command(name = "timeless-perception", version, about)]
struct Cli {
    #[command(flatten)]
    config: timeless_perception::PerceptionConfig,
}

fn main() -> std::process::ExitCode {
    timeless_node::use_stack_runtime();
    timeless_node::init_logging();
    let cli = Cli::parse();
    timeless_node::exit_code(timeless_perception::run(cli.config))
}
