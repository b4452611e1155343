//! `bench --peer`: the CT policy-gradient step against JAX + diffrax on the same problems, both
//! timed in the same run (experiments/peers/jax_diffrax.py, pinned requirements beside it).

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{anyhow, bail, Context, Result};
use nalgebra::DMatrix;
use serde::Deserialize;
use serde_json::json;
use timeless_core::gradient::{AdjointGradient, BackpropGradient};
use timeless_core::ode::SolveOptions;
use timeless_core::policy::Policy;
use timeless_node::UsageError;

use crate::bench_problem::{setup, time_gradient, Setup};

/// The peer script, relative to the workspace root.
const SCRIPT: &str = "experiments/peers/jax_diffrax.py";
/// How to make the interpreter the script runs in.
const SETUP: &str = "python3 -m venv .venv-peers && .venv-peers/bin/pip install -r experiments/peers/requirements.txt";

#[derive(Debug, Deserialize)]
struct PeerOutput {
    jax: String,
    diffrax: String,
    problems: Vec<PeerProblem>,
}

#[derive(Debug, Deserialize)]
struct PeerProblem {
    n: usize,
    m: usize,
    adjoints: std::collections::BTreeMap<String, PeerTiming>,
}

#[derive(Debug, Deserialize)]
struct PeerTiming {
    median_seconds: f64,
    gradient: Vec<Vec<f64>>,
}

fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    m.row_iter().map(|r| r.iter().copied().collect()).collect()
}

fn problem(s: &Setup, opts: (f64, f64)) -> serde_json::Value {
    let (n, m) = (s.task.a.nrows(), s.task.b.ncols());
    let k = DMatrix::from_column_slice(m, n, &s.policy.params()[..m * n]);
    json!({
        "n": n, "m": m,
        "a": rows(&s.task.a), "b": rows(&s.task.b), "q": rows(&s.task.q), "r": rows(&s.task.r),
        "k": rows(&k), "x0": rows(&s.x0),
        "horizon": s.task.horizon, "weight": 1.0 / s.x0.ncols() as f64,
        "rtol": opts.0, "atol": opts.1,
    })
}

/// The largest |g_peer − g| / max|g| over the gain's entries (the peer's gradient is m×n, row-major).
fn gradient_gap(ours: &[f64], peer: &[Vec<f64>], m: usize) -> f64 {
    let scale = ours.iter().fold(0.0f64, |a, g| a.max(g.abs())).max(f64::MIN_POSITIVE);
    let mut gap = 0.0f64;
    for (i, row) in peer.iter().enumerate() {
        for (j, g) in row.iter().enumerate() {
            gap = gap.max((g - ours[j * m + i]).abs() / scale);
        }
    }
    gap
}

/// Runs the peer on every size and prints the comparison table (medians of `reps`, same run).
pub fn compare(sizes: &[(usize, usize)], reps: usize, python: &Path) -> Result<()> {
    if !python.exists() {
        return Err(UsageError::new("peer-python", format!("{} does not exist: {SETUP}", python.display())).into());
    }
    let (rtol, atol) = (1e-6, 1e-8);
    let opts = SolveOptions::dopri5(rtol, atol);
    let setups = sizes.iter().map(|&(n, m)| setup(n, m)).collect::<Result<Vec<_>>>()?;
    let spec = json!({ "reps": reps, "problems": setups.iter().map(|s| problem(s, (rtol, atol))).collect::<Vec<_>>() });
    let file = std::env::temp_dir().join(format!("timeless-peer-{}.json", std::process::id()));
    std::fs::write(&file, spec.to_string()).with_context(|| format!("writing {}", file.display()))?;
    eprintln!("bench --peer: running {SCRIPT} with {} (jit compile, then {reps} reps per size)", python.display());
    let output = Command::new(python).arg(script()?).arg(&file).output().context("running the peer script")?;
    let _ = std::fs::remove_file(&file);
    if !output.status.success() {
        bail!("{SCRIPT} failed ({}):\n{}", output.status, String::from_utf8_lossy(&output.stderr));
    }
    let peer: PeerOutput = serde_json::from_slice(&output.stdout).context("reading the peer's JSON")?;
    println!(
        "## Peer: one policy-gradient step against JAX {} + diffrax {} (CPU, float64; Dopri5, rtol {rtol:e}, atol {atol:e}; medians of {reps}, this run)\n",
        peer.jax, peer.diffrax
    );
    println!("| (n, m) | timeless CT adjoint ms | diffrax BacksolveAdjoint ms | diffrax / timeless | timeless CT backprop ms | diffrax RecursiveCheckpointAdjoint ms | diffrax / timeless | max gradient gap (rel.) |");
    println!("|---|---|---|---|---|---|---|---|");
    for (s, p) in setups.iter().zip(&peer.problems) {
        let backsolve = p.adjoints.get("backsolve").ok_or_else(|| anyhow!("peer: no backsolve timing"))?;
        let checkpoint =
            p.adjoints.get("recursive_checkpoint").ok_or_else(|| anyhow!("peer: no recursive_checkpoint timing"))?;
        let adjoint = time_gradient(s, &s.model, &mut AdjointGradient::new(opts), reps)?;
        let backprop = time_gradient(s, &s.model, &mut BackpropGradient::new(opts), reps)?.seconds;
        let gap = gradient_gap(&adjoint.gradient, &backsolve.gradient, p.m).max(gradient_gap(
            &adjoint.gradient,
            &checkpoint.gradient,
            p.m,
        ));
        let adjoint = adjoint.seconds;
        println!(
            "| ({}, {}) | {:.3} | {:.3} | {:.2} | {:.3} | {:.3} | {:.2} | {gap:.1e} |",
            p.n,
            p.m,
            adjoint * 1e3,
            backsolve.median_seconds * 1e3,
            backsolve.median_seconds / adjoint,
            backprop * 1e3,
            checkpoint.median_seconds * 1e3,
            checkpoint.median_seconds / backprop,
        );
    }
    println!();
    Ok(())
}

/// The script's path: from the workspace root, or from the crate's source folder.
fn script() -> Result<PathBuf> {
    let here = Path::new(SCRIPT);
    if here.exists() {
        return Ok(here.to_path_buf());
    }
    let from_crate = Path::new(env!("CARGO_MANIFEST_DIR")).join("peers/jax_diffrax.py");
    from_crate.exists().then_some(from_crate).ok_or_else(|| anyhow!("{SCRIPT} not found (run from the workspace root)"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_gap_reads_the_peer_row_major() {
        // K is 2×3, ours column-major: [k00, k10, k01, k11, k02, k12].
        let ours = [1.0, 4.0, 2.0, 5.0, 3.0, 6.0];
        let peer = vec![vec![1.0, 2.0, 3.0], vec![4.0, 5.0, 6.0]];
        assert_eq!(gradient_gap(&ours, &peer, 2), 0.0);
        let off = vec![vec![1.0, 2.0, 3.0], vec![4.0, 5.0, 6.6]];
        assert!((gradient_gap(&ours, &off, 2) - 0.1).abs() < 1e-12);
    }
}
