//! `timeless-plant`: the simulated plant process.

use clap::Parser;

/// The simulated plant: exact zero-order hold between commands; the clock in sim-time mode.
#[derive(Debug, Parser)]
#[command(name = "timeless-plant", version, about)]
struct Cli {
    #[command(flatten)]
    config: timeless_plant::PlantConfig,
}

fn main() -> std::process::ExitCode {
    timeless_node::use_stack_runtime();
    timeless_node::init_logging();
    let cli = Cli::parse();
    timeless_node::exit_code(timeless_plant::run(cli.config))
}
