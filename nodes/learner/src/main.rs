//! `timeless-learner`: the agent.

use clap::Parser;

/// The agent: runs episodes, fits the model, trains and publishes the policy, checkpoints.
#[derive(Debug, Parser)]
#[command(name = "timeless-learner", version, about)]
struct Cli {
    #[command(flatten)]
    config: timeless_learner::LearnerNodeConfig,
}

/// Buffers of a few cache lines start on one, so the solver's vector loads do not straddle two.
#[global_allocator]
static ALLOCATOR: timeless_core::alloc::CacheLineAlloc = timeless_core::alloc::CacheLineAlloc;

fn main() -> std::process::ExitCode {
    timeless_node::use_stack_runtime();
    timeless_node::init_logging();
    let cli = Cli::parse();
    timeless_node::exit_code(timeless_learner::run(cli.config))
}
