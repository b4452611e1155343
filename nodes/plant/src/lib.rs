//! The plant node: a [`Simulator`](timeless_core::sim::simulator::Simulator) behind the plant contract.
//! It answers `plant/spec`, resets on each Start, pushes each due sample (sim time) or its state
//! at a fixed rate (wall clock) on `plant/state`, applies `controller/cmd`, and publishes the
//! true cost of every policy it sees on `eval`.

mod config;
mod evaluation;
mod machine;
#[cfg(test)]
mod tests;

pub use config::{PlantConfig, SimulatorArg};
pub use machine::{Job, PlantIn, PlantMachine, PlantOut};

use anyhow::Result;
use std::sync::Arc;
use timeless_core::lqr::LqrTask;
use timeless_core::sim::plants::{Acrobot, CartPole, FieldSimulator, Pendulum};

use timeless_core::eval::rollout::RolloutEvaluator;
use timeless_core::eval::Evaluate;
use timeless_core::sim::simulator::{LqrSimulator, Simulator};
use timeless_msgs::ClockMode;
use timeless_node::{Lane, Shell};

/// The simulator the flags name, and what evaluates policies on its task.
pub fn simulator(config: &PlantConfig, clock: ClockMode) -> Result<(Box<dyn Simulator>, Arc<dyn Evaluate>)> {
    Ok(match config.simulator {
        SimulatorArg::Lqr => {
            let task = LqrTask::random(config.n, config.m, config.seed)?;
            let mut sim = LqrSimulator::new(task.clone(), 0.01)?;
            if let Some(dt) = config.dt {
                sim.set_nominal_dt(dt);
            }
            let sim: Box<dyn Simulator> = match clock {
                // Real time: events at arbitrary instants, stepped in exact 1 µs quanta.
                ClockMode::WallClock => Box::new(sim.with_time_quantum(1e-6)?),
                ClockMode::SimTime => Box::new(sim),
            };
            // J* and the static optimum of a (64, 8) task take ≈ 35 s: computed once per task.
            (sim, Arc::new(timeless_node::CachedReferences(Arc::new(task))))
        }
        SimulatorArg::Cartpole
        | SimulatorArg::PendulumSwingup
        | SimulatorArg::CartpoleSwingup
        | SimulatorArg::AcrobotSwingup => {
            let mut sim = match config.simulator {
                SimulatorArg::Cartpole => FieldSimulator::cartpole(CartPole::default(), config.seed),
                SimulatorArg::CartpoleSwingup => FieldSimulator::cartpole_swingup(CartPole::default(), config.seed),
                SimulatorArg::AcrobotSwingup => FieldSimulator::acrobot_swingup(Acrobot::default(), config.seed),
                _ => FieldSimulator::pendulum_swingup(Pendulum::default(), config.seed),
            };
            if let Some(dt) = config.dt {
                sim.set_nominal_dt(dt);
            }
            let judge = Arc::new(RolloutEvaluator::of_simulator(&sim));
            (Box::new(sim), judge)
        }
    })
}

/// Runs the plant node until Shutdown, SIGINT or SIGTERM.
pub fn run(config: PlantConfig) -> Result<()> {
    config.validate()?;
    let mut shell = Shell::open("plant", &config.common)?;
    let clock = shell.clock;
    // A fleet's robot draws its own initial states from the same task.
    let x0_seed = config.common.robot_seed(config.seed);
    let (sim, judge) = simulator(&config, clock)?;
    let mut machine =
        PlantMachine::new(sim, Some(judge), clock, x0_seed, config.state_rate).with_robot(config.common.robot);
    if config.skip_eval {
        // Four plants each computing the (64, 8) references on two cores doubled the wait for
        // robot 0's first evaluation (40 s against 20 s).
        machine = machine.without_evaluation();
    }
    let keys = shell.keys.clone();
    // Sim time: the lockstep chain's messages run the machine where they arrive.
    shell.deliver_inline();
    shell.subscribe(&keys.episode(), PlantIn::Episode)?;
    shell.subscribe(&keys.schedule(), PlantIn::Schedule)?;
    shell.subscribe(&keys.cmd(), PlantIn::Cmd)?;
    if !config.skip_eval {
        shell.subscribe(&keys.policy(), PlantIn::Policy)?;
    }
    shell.subscribe(&keys.perception_info(), PlantIn::Perception)?;
    shell.serve(&keys.spec(), |_, q| PlantIn::Spec(q))?;
    let state = shell.publisher(&keys.plant_state(), Lane::Control)?;
    let eval = shell.publisher(&keys.eval(), Lane::Bulk)?;
    let machine = shell.run_owned(machine, move |out, io| match out {
        PlantOut::State(s) => Ok(io.publish(state, &s)),
        PlantOut::Eval(e) => Ok(io.publish(eval, &e)),
        PlantOut::Spec(q, spec) => Ok(io.reply(q, &spec)),
        PlantOut::Job(job) => Ok(io.spawn(job.0)),
    })?;
    log_delays(&machine.delays);
    Ok(())
}

/// Logs the delivery-to-application delay of the commands (wall clock).
fn log_delays(delays: &[f64]) {
    if delays.is_empty() {
        return;
    }
    let mut d = delays.to_vec();
    d.sort_by(f64::total_cmp);
    let q = |p: f64| timeless_core::stats::percentile(&d, p) * 1e3;
    let late = d.iter().filter(|&&x| x > 1e-3).count();
    tracing::info!(
        "command delay (observation to application): n={} p50={:.3}ms p99={:.3}ms max={:.3}ms late(>1ms)={}",
        d.len(),
        q(0.5),
        q(0.99),
        q(1.0),
        late
    );
}
