//! `timeless-exp`: the paper's Experiments 1 and 2 in process, and the benchmark table.

mod bench;
mod cli;
mod figures;
mod grid;
mod peak_alloc;
mod references;
mod results;
mod stack;

use std::process::ExitCode;

use clap::Parser;

/// Counts heap bytes so `bench` can report peak memory per gradient.
#[global_allocator]
static ALLOCATOR: peak_alloc::PeakAlloc = peak_alloc::PeakAlloc::new();

fn main() -> ExitCode {
    let cli = cli::Cli::parse();
    match cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            if err.downcast_ref::<cli::UsageError>().is_some()
                || err.downcast_ref::<timeless_core::CoreError>().is_some()
            {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
