//! The learner node: the agent of Algorithm 1 over the real stack.
//!
//! It drives the episodes (policy, Start, collection until perception's End, retries when an
//! attempt stalls or a node restarts), fits the model and trains the policy with core's
//! learners (`--method ct|dt|ce`), waits for the plant's evaluation of each new policy, prints
//! a per-episode line, and checkpoints: `state.json` (rewritten atomically, small) and
//! `buffer.cbor` (appended). `--resume` continues bit for bit.

mod checkpoint;
mod config;
mod machine;
mod report;
#[cfg(test)]
mod tests;

pub use checkpoint::{Checkpoint, State};
pub use config::LearnerNodeConfig;
pub use machine::{transitions, Completed, LearnerIn, LearnerMachine, LearnerOut, RobotIn, MAX_ATTEMPTS, NEEDED};

use anyhow::{anyhow, bail, Context, Result};
use timeless_core::learner::{Learner, LearnerConfig};
use timeless_core::sim::intervals::IntervalDistribution;
use timeless_msgs::{Keys, PlantSpec};
use timeless_node::{wire, Lane, Shell};

/// Attempt numbers unique to this process: a restarted learner's attempts never clash.
fn attempt_base() -> u64 {
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos());
    ((nanos as u64) ^ ((std::process::id() as u64) << 40)) << 12
}

/// Runs the learner node: the whole experiment, then Shutdown.
pub fn run(config: LearnerNodeConfig) -> Result<()> {
    config.validate()?;
    let mut shell = Shell::open("learner", &config.common)?;
    // Training an episode legitimately takes long: the launcher judges the learner by its
    // heartbeat, not by how long one event takes.
    shell.max_busy(None);
    // A fleet's robots: robot 0 declares the task (and evaluates); every robot must agree on
    // its shape and say which robot it is.
    let robot_keys = shell.keys.fleet(config.robots);
    let spec = fleet_spec(&shell, &robot_keys, config.robots)?;
    let task = wire::task_from_spec(&spec).context("the plant's spec")?;
    // Recorded in results.json; the learner itself only plans with the nominal dt.
    let perception = shell.perception_spec_at(&robot_keys[0])?;
    let controller = shell.controller_spec_at(&robot_keys[0])?;
    tracing::info!(
        simulator = spec.simulator,
        n = spec.n,
        m = spec.m,
        horizon = spec.horizon,
        intervals = perception.intervals,
        err = perception.err,
        compensate = controller.compensate,
        "task from plant/spec and perception/spec"
    );
    let mut core_config = LearnerConfig::for_task(config.method, IntervalDistribution::consistent(spec.dt)?, &task);
    core_config.seed = config.seed;
    config.learner.apply(&mut core_config)?;
    // After the flags: they set the single-robot budget the fleet multiplies.
    let core_config = core_config.for_fleet(config.robots.unwrap_or(1));
    let resolved = core_config.clone();
    let mut learner = Learner::new(core_config, task)?;
    let checkpoint = Checkpoint::new(&config.out);
    let mut state = resumed(&config, &checkpoint, &mut learner)?;
    std::fs::create_dir_all(&config.out).with_context(|| format!("creating {}", config.out.display()))?;
    let mut machine =
        LearnerMachine::new(learner, shell.clock, config.episodes, state.version, config.retry_after, attempt_base());
    if let Some(robots) = config.robots {
        machine = machine.with_fleet(robots);
    }
    machine.also_wait_for(&config.wait_for);
    let keys = shell.keys.clone();
    for (i, robot) in (0u64..).zip(&robot_keys) {
        shell.subscribe(&robot.obs(), move |o| LearnerIn::Robot(i, RobotIn::Obs(o)))?;
        shell.subscribe(&robot.cmd(), move |c| LearnerIn::Robot(i, RobotIn::Cmd(c)))?;
        shell.subscribe(&robot.episode_end(), move |e| LearnerIn::Robot(i, RobotIn::Episode(e)))?;
    }
    shell.subscribe(&robot_keys[0].eval(), LearnerIn::Eval)?;
    shell.serve(&keys.position(), |_, q| LearnerIn::Position(q))?;
    shell.watch_peers()?;
    // The same lane as the Start that names it: one priority queue, so the policy is never
    // overtaken by its Start (a controller would reject the episode's observations).
    let policy = shell.publisher(&keys.policy(), Lane::Control)?;
    let episodes =
        robot_keys.iter().map(|k| shell.publisher(&k.episode(), Lane::Control)).collect::<Result<Vec<_>>>()?;
    let report = shell.publisher(&keys.report(), Lane::Bulk)?;
    println!("{}", report::HEADER);
    shell.run(&mut machine, |out, io| {
        match out {
            LearnerOut::Policy(p) => io.publish(policy, &p),
            LearnerOut::Episode(e) => {
                for &episode in &episodes {
                    io.publish(episode, &e);
                }
            }
            LearnerOut::Position(q, pos) => io.reply(q, &pos),
            LearnerOut::Report(r) => io.publish(report, &r),
            LearnerOut::Completed(done) => {
                let done = *done;
                println!("{}", report::line(&done.row, &done.references));
                state.rows.push(done.row);
                state.episodes = state.rows.last().map_or(0, |r| r.episode + 1);
                state.version = done.version;
                state.learner = done.snapshot;
                state.references = Some(done.references);
                state.references_seconds = done.references_seconds;
                checkpoint.save(&mut state, &done.transitions)?;
                let specs = report::Specs { plant: &spec, perception: &perception, controller: &controller };
                report::write(&config, &resolved, &specs, &state)?;
            }
        }
        Ok(())
    })?;
    match machine.failure.take() {
        Some(why) => Err(anyhow!(why)),
        None => Ok(()),
    }
}

/// The task's spec, from robot 0's plant: every robot of a fleet must agree on its shape and
/// say which robot it is.
fn fleet_spec<I: Send + 'static>(shell: &Shell<I>, robot_keys: &[Keys], robots: Option<u64>) -> Result<PlantSpec> {
    let spec = shell.plant_spec_at(&robot_keys[0])?;
    if let Some(robots) = robots {
        for (i, keys) in robot_keys.iter().enumerate() {
            let other = if i == 0 { spec.clone() } else { shell.plant_spec_at(keys)? };
            if other.robot != Some(i as u64) || (other.n, other.m) != (spec.n, spec.m) {
                bail!(
                    "fleet of {robots}: the plant at {} declares robot {:?} with (n, m) = ({}, {}); expected robot {i} with ({}, {}) (start it with --robot {i})",
                    keys.spec().key(), other.robot, other.n, other.m, spec.n, spec.m
                );
            }
        }
    }
    Ok(spec)
}

/// The run's state: fresh, or (with `--resume`) the checkpoint's, restored into `learner`.
fn resumed(config: &LearnerNodeConfig, checkpoint: &Checkpoint, learner: &mut Learner) -> Result<State> {
    let state = State::fresh(learner.snapshot());
    if config.resume {
        match checkpoint.load()? {
            Some((saved, transitions)) => {
                tracing::info!(episodes = saved.episodes, samples = transitions.len(), "resumed from checkpoint");
                learner.resume(saved.learner.clone(), transitions).context("restoring the checkpoint")?;
                return Ok(saved);
            }
            None => tracing::warn!("--resume: no checkpoint in {}, starting fresh", config.out.display()),
        }
    }
    Ok(state)
}
