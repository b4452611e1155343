//! `exp2 --stack`: Experiment 2 over the real processes (sim time), through `timeless-launch`.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};

use timeless_launch::{Clock, LaunchSpec};

use crate::grid::GridSpec;
use crate::results::{ExperimentResults, RunResult};

/// The launcher next to this executable, built first when run under `cargo run`.
pub(crate) fn launcher() -> Result<PathBuf> {
    let dir =
        std::env::current_exe()?.parent().map(Path::to_path_buf).ok_or_else(|| anyhow!("no executable folder"))?;
    let bin = dir.join("timeless-launch");
    if !bin.exists() {
        let cargo = std::env::var_os("CARGO")
            .ok_or_else(|| anyhow!("{} not found: cargo build --release --workspace", bin.display()))?;
        let mut cmd = Command::new(cargo);
        cmd.args(["build", "-p", "timeless-launch"]);
        if dir.file_name().is_some_and(|n| n == "release") {
            cmd.arg("--release");
        }
        if !cmd.status().context("building timeless-launch")?.success() {
            bail!("building timeless-launch failed");
        }
    }
    Ok(bin)
}

/// Runs one launch file to its end (log in `dir/<name>.log`, runs under `dir/runs`) and returns
/// the learner's run from its results.json.
pub(crate) fn launch_one(launcher: &Path, file: &Path, ns: &str, dir: &Path, name: &str) -> Result<RunResult> {
    let output = Command::new(launcher)
        .arg(file)
        .args(["--ns", ns, "--runs-dir"])
        .arg(dir.join("runs"))
        .output()
        .context("running timeless-launch")?;
    let log = dir.join(format!("{name}.log"));
    std::fs::write(&log, [output.stdout.as_slice(), output.stderr.as_slice()].concat())?;
    if !output.status.success() {
        bail!("{name} failed ({}); see {}", output.status, log.display());
    }
    let one = crate::results::read(&dir.join("runs/latest/results.json"))?;
    one.runs.into_iter().next().ok_or_else(|| anyhow!("{name}: empty results"))
}

/// Runs the (n, 8) task's stack in sim time (a fleet of `robots`, or one robot) under `out/name`;
/// returns the learner's run and the seconds the processes ran.
pub(crate) fn launch_task(
    out: &std::path::Path,
    name: &str,
    (n, seed): (usize, u64),
    robots: Option<u64>,
    episodes: u64,
    learner: impl FnOnce(LaunchSpec) -> LaunchSpec,
) -> Result<(RunResult, f64)> {
    let seed = seed as i64;
    let dir = out.join(name);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let spec = LaunchSpec::new(name, Clock::Sim)
        .with_viz(false)
        .dt(0.01)
        .set("plant", "n", n as i64)
        .set("plant", "m", 8)
        .set("plant", "seed", seed)
        .set("perception", "intervals", "uniform")
        .set("perception", "err", 2.0)
        .set("perception", "seed", seed)
        .set("controller", "seed", seed)
        .set("learner", "method", "ct")
        .set("learner", "episodes", episodes as i64)
        .set("learner", "seed", seed)
        .set("learner", "nice", 10);
    let mut spec = learner(spec);
    spec.fleet = robots;
    let file = dir.join(format!("{name}.toml"));
    spec.write(&file)?;
    eprintln!("[stack] {name}: {episodes} episodes");
    let started = Instant::now();
    let ns = format!("exp-{}-{name}", std::process::id());
    let run = launch_one(&launcher()?, &file, &ns, &dir, name)?;
    Ok((run, started.elapsed().as_secs_f64()))
}

/// Runs every cell of the grid as a sim-time stack, one after the other.
pub fn run(spec: &GridSpec, out: &Path) -> Result<ExperimentResults> {
    let launcher = launcher()?;
    let dir = out.join("stack");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let runs = spec.runs();
    let mut results = Vec::with_capacity(runs.len());
    for (i, run) in runs.iter().enumerate() {
        let name = format!(
            "{}-n{}-m{}-{}-e{}-s{}",
            run.method.name(),
            run.n,
            run.m,
            run.intervals.kind,
            run.intervals.err,
            run.seed
        );
        let file = dir.join(format!("{name}.toml"));
        let kind = run.intervals.kind.to_string();
        let seed = run.seed as i64;
        // The figures come from results.json; a recording per cell would only slow the grid.
        LaunchSpec::new(&name, Clock::Sim)
            .with_viz(false)
            .dt(run.intervals.dt)
            .set("plant", "n", run.n as i64)
            .set("plant", "m", run.m as i64)
            .set("plant", "seed", seed)
            .set("perception", "intervals", kind.as_str())
            .set("perception", "err", run.intervals.err)
            .set("perception", "seed", seed)
            .set("controller", "seed", seed)
            .set("learner", "method", run.method.name())
            .set("learner", "episodes", spec.episodes as i64)
            .set("learner", "seed", seed)
            .set("perception", "obs_noise", spec.obs_noise)
            .write(&file)?;
        eprintln!("[{}/{}] {name}", i + 1, runs.len());
        let ns = format!("exp-{}-{name}", std::process::id()).replace('.', "_");
        let mut run_result = launch_one(&launcher, &file, &ns, &dir, &name)?;
        run_result.setup.intervals = kind;
        results.push(run_result);
    }
    Ok(ExperimentResults { experiment: "exp2-stack".into(), runs: results })
}
