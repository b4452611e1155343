//! `timeless-exp`: the paper's Experiments 1 and 2 in process, and the benchmark table.

mod bench;
mod bench_estimator;
mod bench_problem;
mod bench_split;
mod bench_swingup;
mod cli;
mod exp3;
mod figures;
mod fleet;
mod grid;
mod learner_speed;
mod peak_alloc;
mod peer;
mod plants;
mod references;
mod reproduce;
mod results;
mod stack;
mod swingup;

use std::process::ExitCode;

use clap::Parser;

/// Counts heap bytes so `bench` can report peak memory per gradient.
#[global_allocator]
static ALLOCATOR: peak_alloc::PeakAlloc = peak_alloc::PeakAlloc::new();

fn main() -> ExitCode {
    timeless_node::exit_code(cli::run(cli::Cli::parse()))
}
