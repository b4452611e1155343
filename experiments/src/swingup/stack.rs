//! `timeless-exp swingup --stack`: every cell over the real processes in sim time, through
//! `timeless-launch`: the task's plant node (it declares bounds and angles, so the learner node
//! takes the same swing-up defaults as in process), the cell's seeds on every node, and the
//! learner flags given to `swingup` in the learner's table.

use anyhow::Result;
use timeless_core::learner::TrainedReference;
use timeless_launch::{Clock, LaunchSpec};

use super::{Cell, SwingupArgs};
use timeless_core::sim::simulator::Simulator;
use timeless_record::RunResult;

/// One cell as a sim-time stack; its runs under `out/stack`. The eval costs are the plant's own
/// (its evaluation set drawn from the cell's seed, where in process every run is judged on seed
/// 0's); the reference is the trained one, as in process (the plant's own for a swing-up is the
/// LQR gain of its linearisation).
pub(super) fn run_cell(
    args: &SwingupArgs,
    cell: &Cell,
    episodes: usize,
    reference: &TrainedReference,
) -> Result<RunResult> {
    let simulator = args.task.simulator(cell.seed).0.name().to_string();
    let name = format!("{}-{simulator}-e{}-s{}", cell.method.name(), cell.err, cell.seed).replace('.', "_");
    let dir = args.out.join("stack");
    std::fs::create_dir_all(&dir)?;
    let seed = cell.seed as i64;
    // The figures come from results.json; a recording per cell would only slow the grid.
    let mut spec = LaunchSpec::new(&name, Clock::Sim)
        .with_viz(false)
        .set("plant", "simulator", simulator.as_str())
        .set("plant", "seed", seed)
        .set("perception", "err", cell.err)
        .set("perception", "seed", seed)
        .set("controller", "seed", seed)
        .set("learner", "method", cell.method.name())
        .set("learner", "episodes", episodes as i64)
        .set("learner", "seed", seed);
    for (key, value) in args.learner.flags() {
        spec = spec.set("learner", key, value);
    }
    let file = dir.join(format!("{name}.toml"));
    spec.write(&file)?;
    let ns = format!("swingup-{}-{name}", std::process::id());
    let mut run = crate::stack::launch_one(&crate::stack::launcher()?, &file, &ns, &dir, &name)?;
    run.references.reference_cost = Some(reference.cost);
    Ok(run)
}
