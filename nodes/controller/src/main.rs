//! `timeless-controller`: applies the latest policy to each observation.

use clap::Parser;

/// Applies the episode's policy to each observation (with a watchdog and a safe command).
#[derive(Debug, Parser)]
#[command(name = "timeless-controller", version, about)]
struct Cli {
    #[command(flatten)]
    config: timeless_controller::ControllerConfig,
}

fn main() -> std::process::ExitCode {
    timeless_node::use_stack_runtime();
    timeless_node::init_logging();
    let cli = Cli::parse();
    timeless_node::exit_code(timeless_controller::run(cli.config))
}
