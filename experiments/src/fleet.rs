//! `timeless-exp fleet`: the fleet's throughput goal over the real stack (sim time). For each
//! task, one robot learns for `--single-episodes`; then a fleet of `--robots` learns on the same
//! task (same seeds, robot 0's streams are the single robot's). The table says when the fleet's
//! eval/J* first reaches the single robot's final one, in wall seconds from the first Start, and
//! what each learner did per second.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use timeless_launch::LaunchSpec;

use crate::learner_speed::{in_process, Phases};
use crate::results::{ExperimentResults, RunResult};
use crate::stack::launch_task;
use timeless_core::learner::{FleetSteps, LearnerConfig, Method};
use timeless_core::sim::intervals::IntervalDistribution;

/// Flags of `timeless-exp fleet`.
#[derive(Debug, Args)]
pub struct FleetArgs {
    /// State dimensions of the tasks (m = 8, e = 2, uniform intervals, dt = 0.01, CT).
    #[arg(long, default_value = "8,64", value_delimiter = ',')]
    n: Vec<usize>,
    /// Robots of the fleet.
    #[arg(long, default_value_t = 4)]
    robots: u64,
    /// Episodes of the single robot (its final eval/J* is the target).
    #[arg(long, default_value_t = 30)]
    single_episodes: u64,
    /// Updates of the fleet (each learns from `robots` episodes).
    #[arg(long, default_value_t = 12)]
    fleet_episodes: u64,
    /// Task seed (also every node's and the learner's seed).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The fleet learner's policy steps per update, one fleet run each: per-robot (one robot
    /// episode's per robot) and/or per-update (one robot episode's).
    #[arg(long, default_value = "per-robot,per-update", value_delimiter = ',', value_parser = timeless_node::named::<FleetSteps>())]
    fleet_steps: Vec<FleetSteps>,
    /// Output folder: results.json (every run), the launch files, logs and run folders.
    #[arg(long, default_value = "out/fleet")]
    out: PathBuf,
}

impl FleetArgs {
    fn validate(&self) -> Result<()> {
        if self.n.is_empty() || self.n.contains(&0) {
            bail!(timeless_node::UsageError::new("n", "at least one dimension, each ≥ 1"));
        }
        if !(1..=timeless_msgs::MAX_ROBOTS).contains(&self.robots) {
            bail!(timeless_node::UsageError::new("robots", format!("1 to {}", timeless_msgs::MAX_ROBOTS)));
        }
        if self.single_episodes == 0 || self.fleet_episodes == 0 {
            bail!(timeless_node::UsageError::new("single-episodes / fleet-episodes", "at least 1"));
        }
        Ok(())
    }
}

/// What one run did, read from its results.json.
struct Measured {
    ratios: Vec<f64>,
    walls: Vec<f64>,
    samples: Vec<u64>,
    /// Policy gradient steps per second of the policy phase ([`Phases::rate`]).
    step_rate: f64,
    process_seconds: f64,
}

impl Measured {
    fn of(run: &RunResult, process_seconds: f64) -> Result<Self> {
        let reference = run.reference();
        let walls = run
            .episodes
            .iter()
            .map(|e| e.wall_seconds.context("a stack run records wall_seconds"))
            .collect::<Result<_>>()?;
        Ok(Self {
            ratios: run.episodes.iter().map(|e| e.eval_cost / reference).collect(),
            walls,
            samples: run.episodes.iter().map(|e| e.samples.unwrap_or(0)).collect(),
            step_rate: Phases::of(run).rate(),
            process_seconds,
        })
    }
}

/// When `run` first reaches `target`: the update, its eval/J*, its wall seconds, their ratio to
/// `single_wall`, the same from the first evaluation on, and the samples until then (or "never",
/// the best eval/J*, and dashes).
fn reaching(run: &Measured, target: f64, single_wall: f64, single_after: f64) -> [String; 7] {
    match run.ratios.iter().position(|r| *r <= target) {
        Some(k) => [
            k.to_string(),
            format!("{:.5}", run.ratios[k]),
            format!("{:.2}", run.walls[k]),
            format!("{:.2}", run.walls[k] / single_wall),
            format!("{:.2}", run.walls[k] - run.walls[0]),
            format!("{:.2}", (run.walls[k] - run.walls[0]) / single_after),
            run.samples[..=k].iter().sum::<u64>().to_string(),
        ],
        None => {
            let best = run.ratios.iter().copied().fold(f64::INFINITY, f64::min);
            let none = || "-".to_string();
            ["never".into(), format!("{best:.5}"), none(), none(), none(), none(), none()]
        }
    }
}

/// The table's header line.
fn header() -> String {
    format!(
        "{:>3} {:>9} {:>9} {:>8} {:>8} | {:>10} {:>6} {:>9} {:>8} {:>7} {:>8} {:>7} {:>9} {:>7} | {:>7} {:>8} {:>7} | {:>10} {:>10} | {:>10} {:>10}",
        "n", "single", "wall s", "after 0", "samples", "steps", "update", "fleet", "wall s", "ratio", "after 0",
        "ratio", "samples", "updates", "control", "wall s", "ratio", "1: smp/s", "F: smp/s", "1: step/s", "F: step/s"
    )
}

/// Samples per wall second and policy steps per second of the policy phase.
fn per_second(m: &Measured) -> (f64, f64) {
    let samples: u64 = m.samples.iter().sum();
    let wall = *m.walls.last().expect("episodes");
    (samples as f64 / wall, m.step_rate)
}

/// One row: the single robot's target, a fleet's first update at or below it, the control's.
fn row(n: usize, steps: FleetSteps, single: &Measured, fleet: &Measured, control: &Measured) -> Result<String> {
    let target = *single.ratios.last().context("the single robot ran no episode")?;
    let single_wall = *single.walls.last().expect("as many walls as ratios");
    // From the first evaluation on: without the plant's one-off references (J*, the best
    // static gain), which it computes before it can score the first policy.
    let single_after = single_wall - single.walls[0];
    let [update, ratio, wall, speed, after, speed_after, samples] = reaching(fleet, target, single_wall, single_after);
    let [c_episode, _, c_wall, c_speed, ..] = reaching(control, target, single_wall, single_after);
    let ((single_sps, single_steps), (fleet_sps, fleet_steps)) = (per_second(single), per_second(fleet));
    let single_samples: u64 = single.samples.iter().sum();
    Ok(format!(
        "{n:>3} {target:>9.5} {single_wall:>9.2} {single_after:>8.2} {single_samples:>8} | {:>10} {update:>6} {ratio:>9} {wall:>8} {speed:>7} {after:>8} {speed_after:>7} {samples:>9} {:>7} | {c_episode:>7} {c_wall:>8} {c_speed:>7} | {single_sps:>10.0} {fleet_sps:>10.0} | {single_steps:>10.0} {fleet_steps:>10.0}",
        steps.name(),
        fleet.ratios.len()
    ))
}

/// Runs the single robot, its control and a fleet per step mode on each task; prints the tables.
pub fn run(args: &FleetArgs) -> Result<()> {
    args.validate()?;
    let (mut all, mut lines) = (Vec::new(), vec![header()]);
    let mut phase_lines = vec![format!("{:>3} {:<20} {} {:>13}", "n", "learner", Phases::HEADER, "/ in process")];
    for &n in &args.n {
        let task = (n, args.seed);
        let baseline = in_process(task, args.single_episodes)?;
        let single_name = format!("single-n{n}");
        let (single_run, single_process) =
            launch_task(&args.out, &single_name, task, None, args.single_episodes, |s| s)?;
        // The control: one robot whose learning rate decays per episode as the fleet's does per
        // update, so the table can tell the fleet's data from its schedule.
        let decay = LearnerConfig::new(Method::Ct, IntervalDistribution::consistent(0.01)?).lr_decay_episodes;
        let schedule = |s: LaunchSpec| s.set("learner", "lr_decay_episodes", decay / args.robots as f64);
        let control_name = format!("single-schedule-n{n}");
        let (control_run, _) = launch_task(&args.out, &control_name, task, None, args.single_episodes, schedule)?;
        let single = Measured::of(&single_run, single_process)?;
        let control = Measured::of(&control_run, 0.0)?;
        let in_rate = Phases::of(&baseline).rate();
        let mut phases = |what: &str, run: &RunResult| {
            let p = Phases::of(run);
            phase_lines.push(format!("{n:>3} {what:<20} {} {:>13.2}", p.columns(), p.rate() / in_rate));
        };
        phases("in process", &baseline);
        phases("single", &single_run);
        for &steps in &args.fleet_steps {
            let name = format!("fleet{}-{}-n{n}", args.robots, steps.name());
            let with_steps = |s: LaunchSpec| s.set("learner", "fleet_steps", steps.name());
            let (fleet_run, fleet_process) =
                launch_task(&args.out, &name, task, Some(args.robots), args.fleet_episodes, with_steps)?;
            let fleet = Measured::of(&fleet_run, fleet_process)?;
            lines.push(row(n, steps, &single, &fleet, &control)?);
            eprintln!(
                "[fleet] n = {n}, {}: processes ran {:.1} s (single) and {:.1} s (fleet); fleet curve {:?}; walls {:?}",
                steps.name(),
                single.process_seconds,
                fleet.process_seconds,
                fleet.ratios.iter().map(|r| format!("{r:.5}")).collect::<Vec<_>>(),
                fleet.walls.iter().map(|w| format!("{w:.2}")).collect::<Vec<_>>(),
            );
            phases(&format!("fleet {}", steps.name()), &fleet_run);
            all.push(fleet_run);
        }
        eprintln!(
            "[fleet] n = {n}: single curve {:?}",
            single.ratios.iter().map(|r| format!("{r:.5}")).collect::<Vec<_>>()
        );
        all.extend([baseline, single_run, control_run]);
    }
    let results = ExperimentResults { experiment: "fleet".into(), runs: all };
    std::fs::write(args.out.join("results.json"), serde_json::to_vec_pretty(&results)?)?;
    let (table, phases) = (lines.join("\n"), phase_lines.join("\n"));
    std::fs::write(args.out.join("table.txt"), format!("{table}\n"))?;
    std::fs::write(args.out.join("phases.txt"), format!("{phases}\n"))?;
    println!("{table}");
    println!(
        "single: one robot's final eval/J* and its wall seconds from the first Start to the last evaluation (and from the first evaluation on, `after 0`: without the plant's one-off references); steps: the fleet's policy steps per update (per-robot: one robot episode's per robot; per-update: one robot episode's); fleet: the first update whose eval/J* is at or below the single robot's final, its wall seconds, their ratio to the single robot's (the goal: ≤ 0.5), the same from the first evaluation on, the samples learned from until then, and the updates run; control: the first episode of one robot whose learning rate decays per episode as the fleet's per update (lr_decay_episodes / robots) at or below the single robot's final, its wall seconds and their ratio (what the schedule alone gives); smp/s: samples per wall second; step/s: policy gradient steps per second of the policy phase (as in the phases table)."
    );
    println!("{phases}");
    println!(
        "Where each update's time went (medians per update): prepare (the episode into transitions, buffered), the model fit, the policy's gradient steps, the selection; step/s is Σ steps / Σ policy seconds, against the same learner run in process on the same task in this run (the goal: ≥ 0.9)."
    );
    Ok(())
}
