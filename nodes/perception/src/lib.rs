//! The perception node: decides when observations are delivered, which is what makes the
//! control interval inconsistent. Consecutive deliveries are `--intervals` apart (uniform
//! U[dt/e, dt·e] as in the paper, normal, exponential; dt is the plant's nominal interval), each sample is `--latency` seconds old
//! when delivered, and `--drop` loses some. The controller acts on delivery, so the learner
//! sees exactly these intervals.

mod config;
mod machine;
#[cfg(test)]
mod tests;

pub use config::PerceptionConfig;
pub use machine::{PerceptionIn, PerceptionMachine, PerceptionOut};

use anyhow::Result;
use timeless_msgs::Header;
use timeless_node::{Lane, Shell};

/// Runs the perception node until Shutdown, SIGINT or SIGTERM.
pub fn run(config: PerceptionConfig) -> Result<()> {
    config.intervals(0.01)?; // every flag checked before anything starts
    let pipeline = config.latency_dist()?;
    let mut shell = Shell::open("perception", &config.common)?;
    let spec = shell.plant_spec()?;
    // The nominal interval is the plant's: perception delivers around the task's dt.
    let intervals = config.intervals(spec.dt)?;
    let mut machine = PerceptionMachine::new(
        shell.clock,
        intervals,
        config.latency,
        config.drop,
        config.common.robot_seed(config.seed),
        spec.horizon,
        (spec.n, spec.m),
    );
    if !(config.obs_noise.is_finite() && config.obs_noise >= 0.0) {
        return Err(timeless_node::UsageError::new("obs-noise", format!("{} (must be >= 0)", config.obs_noise)).into());
    }
    machine = machine.with_observation_noise(config.obs_noise);
    if let Some(latency) = pipeline {
        tracing::info!(latency = latency.name(), delivery = ?config.delivery, "perception pipeline");
        machine = machine.with_pipeline(latency, config.delivery);
    }
    let keys = shell.keys.clone();
    // Sim time: the lockstep chain's messages run the machine where they arrive.
    shell.deliver_inline();
    shell.subscribe(&keys.episode(), PerceptionIn::Episode)?;
    shell.subscribe(&keys.plant_state(), |state| {
        // The only wall-clock reading: the transport's share of the sample's age.
        let sent = state.header.wall_time_ns;
        let age = Header::new(0, 0.0).wall_time_ns.saturating_sub(sent) as f64 * 1e-9;
        PerceptionIn::State(state, age.min(1.0))
    })?;
    shell.serve(&keys.perception_spec(), |_, q| PerceptionIn::Spec(q))?;
    let obs = shell.publisher(&keys.obs(), Lane::Control)?;
    let info = shell.publisher(&keys.perception_info(), Lane::Bulk)?;
    let schedule = shell.publisher(&keys.schedule(), Lane::Control)?;
    let end = shell.publisher(&keys.episode_end(), Lane::Control)?;
    let machine = shell.run_owned(machine, move |out, io| match out {
        PerceptionOut::Obs(o) => Ok(io.publish(obs, &o)),
        PerceptionOut::Schedule(s) => Ok(io.publish(schedule, &s)),
        PerceptionOut::End(e) => Ok(io.publish(end, &e)),
        PerceptionOut::Spec(q, spec) => Ok(io.reply(q, &spec)),
        PerceptionOut::Info(spec) => Ok(io.publish(info, &spec)),
    })?;
    if machine.stale_dropped > 0 {
        tracing::info!(dropped = machine.stale_dropped, "freshest delivery dropped frames a newer one overtook");
    }
    Ok(())
}
