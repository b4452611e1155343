//! `timeless-plant-check -- <plant command …>`: runs any plant command against the plant contract
//! (docs/plant-contract.md) from outside, as the stack would, and prints PASS/FAIL per duty.
//! Exit 0 when every check passes, 1 when one fails, 2 for bad usage.

mod duties;
mod probe;

use std::process::ExitCode;
use std::time::Duration;

use anyhow::{anyhow, bail, Result};
use clap::Parser;
use timeless_msgs::Keys;

use crate::probe::{zerr, CheckStack, Plant, Probe};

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
    /// The plant command and its own arguments (after `--`); the checker adds what the launcher
    /// would: --connect, --mode=peer, --listen, --zenoh-config (credentials), --ns and --clock.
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

/// The plant started in sim time: spec, liveliness, heartbeat, lockstep, reset, evaluation
/// (and again for a re-sent policy), malformed input, and its exit on the learner's Shutdown.
fn sim_time(cli: &Cli, stack: &CheckStack, report: &mut Report) -> Result<()> {
    let ns = format!("check-sim-{}", std::process::id());
    let keys = Keys::new(&ns).map_err(zerr)?;
    let mut probe = Probe::new(stack, keys.clone())?;
    let alive = zenoh::Wait::wait(
        probe.session.liveliness().declare_subscriber(keys.alive("plant")).history(true).with(flume::unbounded()),
    )
    .map_err(zerr)?;
    let (beats, states, evals) =
        (probe.listen(&keys.heartbeat("plant"))?, probe.listen(&keys.plant_state())?, probe.listen(&keys.eval())?);
    let mut plant = Plant::start(&cli.command, stack, &ns, "sim", &[])?;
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
    report.duty("a re-sent policy is answered again", duties::resent_policy(&mut probe, &evals, &spec, patience));
    report.duty("malformed requests rejected", duties::malformed(&mut probe, &beats));
    probe.shutdown(0)?;
    report.duty("Shutdown: exit 0 within 2 s", exit_zero(&mut plant));
    report.duty("nothing it started survives it", no_survivors(&plant));
    Ok(())
}

/// Exit code 0 within 2 s.
fn exit_zero(plant: &mut Plant) -> Result<String> {
    match plant.exit_within(Duration::from_secs(2)) {
        Ok(Some(0)) => Ok("exit code 0".into()),
        Ok(code) => bail!("exit code {code:?}"),
        Err(why) => bail!("{why}"),
    }
}

/// No process of the plant's group outlives it (its helpers die with it).
fn no_survivors(plant: &Plant) -> Result<String> {
    let left = plant.survivors(Duration::from_secs(2));
    if !left.is_empty() {
        bail!("still running 2 s after the plant exited: {}", left.join(", "));
    }
    Ok("none of its processes is left".into())
}

/// The plant started on the wall clock: states at the declared rate; SIGTERM ends it.
fn wall_clock(cli: &Cli, stack: &CheckStack, report: &mut Report) -> Result<()> {
    let ns = format!("check-wall-{}", std::process::id());
    let keys = Keys::new(&ns).map_err(zerr)?;
    let mut probe = Probe::new(stack, keys.clone())?;
    let states = probe.listen(&keys.plant_state())?;
    let mut plant = Plant::start(&cli.command, stack, &ns, "wall", &[])?;
    let spec = probe.spec(Duration::from_secs_f64(cli.spec_timeout))?;
    probe.start(0, 1)?;
    report.duty("wall clock: states at the declared rate", duties::wall_rate(&states, &spec));
    plant.terminate();
    report.duty("SIGTERM: exit 0 within 2 s", exit_zero(&mut plant));
    report.duty("nothing it started survives SIGTERM", no_survivors(&plant));
    Ok(())
}

/// A fleet's robot 1 that evaluates nothing: its keys under robot/1/, its spec says so, and a
/// policy gets no Eval from it.
fn fleet_robot(cli: &Cli, stack: &CheckStack, report: &mut Report) -> Result<()> {
    let ns = format!("check-fleet-{}", std::process::id());
    let keys = Keys::new(&ns).map_err(zerr)?.robot(1);
    let mut probe = Probe::new(stack, keys.clone())?;
    let evals = probe.listen(&keys.eval())?;
    let _plant = Plant::start(&cli.command, stack, &ns, "sim", &["--robot=1", "--skip-eval"])?;
    let spec = probe.spec(Duration::from_secs_f64(cli.spec_timeout));
    let robot = after(&spec).and_then(|s| match s.robot {
        Some(1) => Ok(format!("answers on {} with robot = 1", keys.spec().key())),
        other => bail!("its spec says robot = {other:?}"),
    });
    report.duty("--robot 1: its keys under robot/1/", robot);
    let spec = spec?;
    let kind = timeless_msgs::PolicyKind::Linear { n: spec.n, m: spec.m, bias: false };
    let params = vec![0.0; spec.n * spec.m];
    let policy = timeless_msgs::PolicyMsg {
        header: probe.header(),
        version: 1,
        kind,
        params,
        exploration_std: 0.0,
        model: None,
    };
    probe.put(&Keys::new(&ns).map_err(zerr)?.policy(), &policy)?;
    let quiet = match evals.recv_timeout(Duration::from_secs(2)) {
        Ok(_) => Err(anyhow!("it published an Eval")),
        Err(_) => Ok("no Eval for a policy in 2 s".to_string()),
    };
    report.duty("--skip-eval: evaluates nothing", quiet);
    Ok(())
}

/// A flag the contract does not know: exit 2 (usage), promptly.
fn bad_flag(cli: &Cli, stack: &CheckStack, report: &mut Report) -> Result<()> {
    let mut plant = Plant::start(&cli.command, stack, "check-bad-flag", "sim", &["--no-such-flag-in-the-contract"])?;
    let result = match plant.exit_within(Duration::from_secs(30)) {
        Ok(Some(2)) => Ok("exit code 2".to_string()),
        Ok(code) => Err(anyhow!("exit code {code:?}")),
        Err(why) => Err(anyhow!("{why}")),
    };
    report.duty("a bad flag: exit 2", result);
    Ok(())
}

fn run(cli: &Cli) -> Result<u32> {
    let stack = CheckStack::new()?;
    println!(
        "checking `{}` against docs/plant-contract.md (router {}, peer mode, handed config with auth)",
        cli.command.join(" "),
        stack.endpoint
    );
    let mut report = Report::default();
    sim_time(cli, &stack, &mut report)?;
    wall_clock(cli, &stack, &mut report)?;
    fleet_robot(cli, &stack, &mut report)?;
    bad_flag(cli, &stack, &mut report)?;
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
