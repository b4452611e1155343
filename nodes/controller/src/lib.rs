//! The controller node: keeps the policies the learner published (versioned), applies the one
//! the current episode names to every observation, u = π(t, x) plus seeded exploration noise,
//! and publishes `controller/cmd`. A watchdog sends the safe command (the plant's u*, zero by default) when observations
//! stop for `watchdog`·dt during an episode (wall clock). It never sends a non-finite command.

mod machine;
#[cfg(test)]
mod tests;

pub use machine::{ControllerIn, ControllerMachine, ControllerOut};

use anyhow::Result;
use clap::Args;
use timeless_node::{CommonArgs, Lane, Shell, UsageError};

/// Flags of the controller node.
#[derive(Debug, Clone, Args)]
pub struct ControllerConfig {
    /// Connection, namespace and clock.
    #[command(flatten)]
    pub common: CommonArgs,
    /// Seed of the exploration noise (observation k of episode e draws from the named stream (seed, e, k)).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Watchdog: send the safe command after this many nominal intervals without an observation.
    #[arg(long, default_value_t = 5.0)]
    pub watchdog: f64,
    /// `model`: act on the state predicted at delivery by the learner's continuous-time model
    /// (sent with each CT policy) over the commands applied since the capture; `none`: on the
    /// observed state, however stale.
    #[arg(long, value_enum, default_value = "none")]
    pub compensate: Compensate,
}

/// Latency compensation of the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Compensate {
    /// Act on the observed state.
    None,
    /// Predict the state at delivery with the learner's model.
    Model,
}

/// Runs the controller node until Shutdown, SIGINT or SIGTERM.
pub fn run(config: ControllerConfig) -> Result<()> {
    if !(config.watchdog.is_finite() && config.watchdog > 0.0) {
        return Err(UsageError::new("watchdog", format!("{} (must be > 0)", config.watchdog)).into());
    }
    let mut shell = Shell::open("controller", &config.common)?;
    let spec = shell.plant_spec()?;
    let seed = config.common.robot_seed(config.seed);
    let machine = ControllerMachine::new(shell.clock, spec.n, spec.m, seed, config.watchdog * spec.dt)
        .with_safe_command(&spec.u_star)
        .with_compensation(config.compensate == Compensate::Model);
    let keys = shell.keys.clone();
    // A fleet's robots all follow the one learner's policy, at the namespace.
    // Sim time: the lockstep chain's messages run the machine where they arrive.
    shell.deliver_inline();
    shell.subscribe(&keys.policy(), ControllerIn::Policy)?;
    shell.subscribe(&keys.episode(), ControllerIn::Episode)?;
    shell.subscribe(&keys.episode_end(), ControllerIn::Episode)?;
    shell.subscribe(&keys.obs(), ControllerIn::Obs)?;
    shell.serve(&keys.controller_spec(), |_, q| ControllerIn::Spec(q))?;
    let cmd = shell.publisher(&keys.cmd(), Lane::Control)?;
    shell.run_owned(machine, move |out, io| match out {
        ControllerOut::Cmd(c) => Ok(io.publish(cmd, &c)),
        ControllerOut::Spec(q, spec) => Ok(io.reply(q, &spec)),
    })?;
    Ok(())
}
