//! The viz node: records every run to Rerun and streams it live. It subscribes to the whole
//! namespace through the same shell as every node, drops the oldest queued message when it falls
//! behind (and counts them), and never publishes: if viz is slow, absent or restarted, nothing
//! else changes.

mod machine;
pub mod results;
mod sink;
#[cfg(test)]
mod tests;

pub use machine::{histogram, Record, RobotIn, Stamp, VizIn, VizMachine, BINS};
pub use sink::{blueprint, Target};

use anyhow::Result;
use clap::Args;
use timeless_node::{CommonArgs, Shell};

/// Flags of the viz node.
#[derive(Debug, Clone, Args)]
pub struct VizConfig {
    /// Connection, namespace and clock.
    #[command(flatten)]
    pub common: CommonArgs,
    /// Where the recording goes, repeatable: `save=PATH` (an .rrd), `connect=rerun+http://127.0.0.1:9876/proxy`
    /// (a running viewer), `spawn` (start `rerun` from PATH).
    #[arg(long, default_value = "save=run.rrd")]
    pub rerun: Vec<Target>,
    /// Record a fleet of this many robots, each under its own entity tree `robot/<i>/` (the
    /// launcher passes it with `fleet = N`). Unset: the stack's one robot.
    #[arg(long)]
    pub robots: Option<u64>,
    /// The recording's id (the launcher passes the run's name).
    #[arg(long, default_value = "timeless")]
    pub recording: String,
}

/// Writes the cost curves of an experiment's results.json to the `--rerun` targets.
pub fn record_results(results: &std::path::Path, targets: &[Target], recording: &str) -> Result<()> {
    let rec = sink::open(recording, targets, None)?;
    for record in results::records(&results::read(results)?) {
        sink::log(&rec, &record)?;
    }
    rec.flush_blocking().map_err(|e| anyhow::anyhow!("{e}"))
}

/// Runs the viz node until Shutdown, SIGINT or SIGTERM.
pub fn run(config: VizConfig) -> Result<()> {
    let rec = sink::open(&config.recording, &config.rerun, config.robots)?;
    let mut shell = Shell::open("viz", &config.common)?;
    shell.drop_oldest_when_full();
    let keys = shell.keys.clone();
    let robot_keys = keys.fleet(config.robots);
    for (i, robot) in (0u64..).zip(&robot_keys) {
        // A fleet's robots each get their own entity tree (robot 0's too).
        let robot_id = config.robots.map(|_| i);
        shell.subscribe(&robot.plant_state(), move |s| VizIn::Robot(robot_id, RobotIn::State(s)))?;
        shell.subscribe(&robot.obs(), move |o| VizIn::Robot(robot_id, RobotIn::Obs(o)))?;
        shell.subscribe(&robot.cmd(), move |c| VizIn::Robot(robot_id, RobotIn::Cmd(c)))?;
        shell.subscribe(&robot.episode(), move |e| VizIn::Robot(robot_id, RobotIn::Episode(e)))?;
        shell.subscribe(&robot.episode_end(), move |e| VizIn::Robot(robot_id, RobotIn::Episode(e)))?;
    }
    // Robot 0's plant evaluates the shared policy: one cost curve.
    shell.subscribe(&robot_keys[0].eval(), VizIn::Eval)?;
    shell.subscribe(&keys.policy(), VizIn::Policy)?;
    shell.subscribe(&keys.report(), VizIn::Report)?;
    shell.watch_peers()?;
    // Series are labelled with the plant's names; a cart-pole is drawn (a plant that never
    // answers leaves the generic labels).
    let mut machine = match shell.plant_spec_at(&robot_keys[0]) {
        Ok(spec) => VizMachine::for_plant(&spec),
        Err(e) => {
            tracing::warn!("no plant spec, generic labels: {e:#}");
            VizMachine::new()
        }
    };
    let mut failures = 0u64;
    let result = shell.run(&mut machine, |record, _io| {
        // A sink that fails (a viewer gone) must not stop the recording of the others.
        if let Err(e) = sink::log(&rec, &record) {
            failures += 1;
            if failures <= 3 {
                tracing::warn!("logging to rerun: {e:#}");
            }
        }
        Ok(())
    });
    rec.flush_blocking().map_err(|e| anyhow::anyhow!("{e}"))?;
    result
}
