//! `timeless-plant-check -- <plant command …>`: runs any plant command against the plant contract
//! (docs/plant-contract.md) from outside, as the stack would, and prints PASS/FAIL per duty.
//! Exit 0 when every check passes, 1 when one fails, 2 for bad usage.

mod duties;
mod probe;

use std::process::ExitCode;
use std::time::Duration;

use anyhow::{anyhow, Context, Result};
use clap::Parser;
use timeless_msgs::Keys;
use timeless_node::SessionConfig;

use crate::probe::{zerr, Plant, Probe};

/// Checks a plant command against the plant contract.
#[derive(Debug, Parser)]
#[command(
    name = "timeless-plant-check",
    version,
    about = "Checks any plant command against the plant contract (docs/plant-contract.md): PASS/FAIL per duty"
)]
struct Cli {
    /// Seconds to wait for each eval (a plant evaluating by rollouts may take a while).
    #[arg(long, default_value_t = 60.0)]
    eval_timeout: f64,
    /// Seconds to wait for the plant to answer its spec after it starts.
    #[arg(long, default_value_t = 60.0)]
    spec_timeout: f64,
    /// The plant command and its own arguments (after `--`); the checker adds --connect, --mode,
    /// --ns and --clock.
    #[arg(required = true, last = true)]
    command: Vec<String>,
}

/// The PASS/FAIL lines and the count of failures.
#[derive(Default)]
struct Report {
    failures: u32,
}

impl Report {
    /// Prints one duty's outcome.
    fn duty(&mut self, name: &str, result: Result<String>) {
        match result {
            Ok(detail) => println!("PASS  {name}: {detail}"),
            Err(e) => {
                self.failures += 1;
                println!("FAIL  {name}: {e:#}");
            }
        }
    }
}

/// A check that depends on an earlier one's outcome fails with its reason.
fn after<T>(earlier: &Result<T>) -> Result<&T> {
    earlier.as_ref().map_err(|e| anyhow!("{e:#}"))
}

/// The plant started in sim time: spec, liveliness, heartbeat, lockstep, reset, evaluation,
/// malformed input.
fn sim_time(cli: &Cli, endpoint: &str, report: &mut Report) -> Result<()> {
    let ns = format!("check-sim-{}", std::process::id());
    let keys = Keys::new(&ns).map_err(zerr)?;
    let mut probe = Probe::new(SessionConfig::client(endpoint).open()?, keys.clone());
    let alive = zenoh::Wait::wait(
        probe.session.liveliness().declare_subscriber(keys.alive("plant")).history(true).with(flume::unbounded()),
    )
    .map_err(zerr)?;
    let (beats, states, evals) =
        (probe.listen(&keys.heartbeat("plant"))?, probe.listen(&keys.plant_state())?, probe.listen(&keys.eval())?);
    let _plant = Plant::start(&cli.command, endpoint, &ns, "sim")?;
    let spec = probe.spec(Duration::from_secs_f64(cli.spec_timeout));
    report.duty("spec answered and well-formed", after(&spec).and_then(duties::spec));
    let spec = spec?;
    report.duty("liveliness token alive/plant", duties::liveliness(&alive));
    report.duty("heartbeat at about 10 Hz", duties::heartbeat(&beats));
    let first = duties::run_lockstep(&mut probe, &states, &spec, 1);
    report.duty("sim-time lockstep", after(&first).and_then(|run| duties::lockstep(run, &spec)));
    let retried = duties::run_lockstep(&mut probe, &states, &spec, 2);
    let reset = after(&first).and_then(|a| duties::reset(a, after(&retried)?, &spec));
    report.duty("reset honoured", reset);
    let patience = Duration::from_secs_f64(cli.eval_timeout);
    report.duty("eval published", duties::evaluation(&mut probe, &evals, &spec, patience));
    report.duty("malformed requests rejected", duties::malformed(&mut probe, &beats));
    Ok(())
}

/// The plant started on the wall clock: states at the declared rate.
fn wall_clock(cli: &Cli, endpoint: &str, report: &mut Report) -> Result<()> {
    let ns = format!("check-wall-{}", std::process::id());
    let keys = Keys::new(&ns).map_err(zerr)?;
    let mut probe = Probe::new(SessionConfig::client(endpoint).open()?, keys.clone());
    let states = probe.listen(&keys.plant_state())?;
    let _plant = Plant::start(&cli.command, endpoint, &ns, "wall")?;
    let spec = probe.spec(Duration::from_secs_f64(cli.spec_timeout))?;
    probe.start(0, 1)?;
    report.duty("wall clock: states at the declared rate", duties::wall_rate(&states, &spec));
    Ok(())
}

fn run(cli: &Cli) -> Result<u32> {
    let endpoint = format!("tcp/127.0.0.1:{}", timeless_node::free_port()?);
    let _router = SessionConfig::router(&endpoint).open().context("starting the router")?;
    println!("checking `{}` against docs/plant-contract.md (router {endpoint})", cli.command.join(" "));
    let mut report = Report::default();
    sim_time(cli, &endpoint, &mut report)?;
    wall_clock(cli, &endpoint, &mut report)?;
    Ok(report.failures)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if !(cli.eval_timeout > 0.0 && cli.spec_timeout > 0.0) {
        eprintln!("error: invalid value for `eval-timeout` or `spec-timeout`: must be > 0");
        return ExitCode::from(2);
    }
    match run(&cli) {
        Ok(0) => {
            println!("the plant keeps the contract");
            ExitCode::SUCCESS
        }
        Ok(n) => {
            println!("{n} check(s) failed");
            ExitCode::FAILURE
        }
        Err(e) => {
            println!("FAIL  {e:#}");
            ExitCode::FAILURE
        }
    }
}
