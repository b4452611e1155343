//! `timeless-exp bench`: the benchmark table of the CT/DT policy-learning cost and memory.

use std::time::Instant;

use anyhow::Result;
use clap::Args;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use timeless_core::gradient::{AdjointGradient, BackpropGradient, ClosedLoopCost, CostGradient, DiscreteBptt};
use timeless_core::kernels::KernelPath;
use timeless_core::learner::{PolicyStep, StartStates, StepBudget};
use timeless_core::lqr::ZohStep;
use timeless_core::model::AffineModel;
use timeless_core::ode::{SolveOptions, Tolerances};
use timeless_core::policy::Policy;

use crate::bench_problem::{setup, time_gradient, Setup};
use crate::results::median;
use crate::ALLOCATOR;

/// Flags of `bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Repetitions of one gradient step (the median is reported).
    #[arg(long, default_value_t = 41)]
    reps: usize,
    /// Repetitions of one episode of policy learning.
    #[arg(long, default_value_t = 5)]
    episode_reps: usize,
    /// Policy gradient steps per episode.
    #[arg(long, default_value_t = 50)]
    steps: usize,
    /// Control intervals dt for the per-episode table, comma separated.
    #[arg(long, default_value = "0.5,0.1,0.05,0.01,0.001", value_delimiter = ',')]
    dts: Vec<f64>,
    /// Task sizes n:m, comma separated.
    #[arg(long, default_value = "8:8,64:8", value_delimiter = ',')]
    sizes: Vec<String>,
    /// Only the latency-compensation table: one prediction of the state at delivery.
    #[arg(long)]
    compensation: bool,
    /// Only the state estimator's table: one filter update and one prediction to the
    /// actuation time, on LQR (8, 8) and the pendulum.
    #[arg(long)]
    estimator: bool,
    /// Only the swing-up table: one gradient step and one episode's training with a neural ODE
    /// ensemble (batch 8; K × H = 1 × 32, 5 × 32, 5 × 64).
    #[arg(long)]
    swingup: bool,
    /// Only the static-gain table: the best static gain's search on each size, staged (the
    /// plant's) against one stage at the final tolerance, both timed in this run.
    #[arg(long)]
    static_gain: bool,
    /// Only the peer table: the same gradient step in JAX + diffrax (experiments/peers), both
    /// timed in this run, with the largest gap between the two gradients.
    #[arg(long)]
    peer: bool,
    /// The Python the peer runs in (make it: python3 -m venv .venv-peers &&
    /// .venv-peers/bin/pip install -r experiments/peers/requirements.txt).
    #[arg(long, default_value = ".venv-peers/bin/python")]
    peer_python: std::path::PathBuf,
    /// The products' kernel path, so a narrower path can be timed on a wider CPU (one this CPU
    /// lacks exits 2); default: the widest this CPU supports.
    #[arg(long, value_parser = timeless_node::named::<KernelPath>())]
    kernel: Option<KernelPath>,
}

/// Peak heap of one gradient per dt: the adjoint's, and DT's BPTT with its tape.
fn peak_table(sizes: &[(usize, usize)], dts: &[f64], opts: SolveOptions) -> Result<()> {
    println!("\n## Peak heap of one gradient vs dt (the adjoint never sees dt; DT's tape is H = T/dt steps)\n");
    println!("| (n, m) | dt | CT adjoint peak KiB | DT BPTT peak KiB | DT tape KiB |");
    println!("|---|---|---|---|---|");
    for &(n, m) in sizes {
        let s = setup(n, m)?;
        for &dt in dts {
            let ct_peak = first_call_peak(&s, &s.model, || Ok(Box::new(AdjointGradient::new(opts))))?;
            let zoh = ZohStep::new(&s.task, dt)?;
            let one_step = AffineModel::new(zoh.phi, zoh.gamma);
            let dt_peak = first_call_peak(&s, &one_step, || Ok(Box::new(DiscreteBptt::new(dt)?)))?;
            let r = time_gradient(&s, &one_step, &mut DiscreteBptt::new(dt)?, 1)?.report;
            println!(
                "| ({n}, {m}) | {dt} | {:.1} | {:.1} | {:.1} |",
                ct_peak as f64 / 1024.0,
                dt_peak as f64 / 1024.0,
                r.stored_bytes as f64 / 1024.0
            );
        }
    }
    Ok(())
}

/// The adjoint step as the learner takes it for an affine model and a linear policy
/// (whitened), against the plain one, both timed in this run.
fn whitened_table(sizes: &[(usize, usize)], opts: SolveOptions, reps: usize) -> Result<()> {
    println!("\n## The same adjoint step as the learner takes it for an affine model and a linear policy: in whitened coordinates z = Lᵀx (Q = LLᵀ; each step's transform and the pull-back of the gradient timed too; the basis L, LᵀAL⁻ᵀ is made once per model, as the learner keeps it for an episode's steps, and timed apart), median of {}\n", reps);
    println!("| (n, m) | plain ms | whitened ms | plain / whitened | basis once per model ms | RHS evals plain · whitened | largest gradient gap (rel. to the largest entry) | cost gap (rel.) |");
    println!("|---|---|---|---|---|---|---|---|");
    for &(n, m) in sizes {
        let s = setup(n, m)?;
        let plain = time_gradient(&s, &s.model, &mut AdjointGradient::new(opts), reps)?;
        let (white, basis_seconds) =
            crate::bench_problem::time_whitened_gradient(&s, &mut AdjointGradient::new(opts), reps)?;
        let scale = plain.gradient.iter().fold(0.0f64, |a, g| a.max(g.abs()));
        let gap = plain.gradient.iter().zip(&white.gradient).fold(0.0f64, |a, (p, w)| a.max((p - w).abs()));
        let rhs = |r: &timeless_core::gradient::GradientReport| r.forward.rhs_evals + r.backward.rhs_evals;
        println!(
            "| ({n}, {m}) | {:.3} | {:.3} | {:.2} | {:.3} | {} · {} | {:.1e} | {:.1e} |",
            plain.seconds * 1e3,
            white.seconds * 1e3,
            plain.seconds / white.seconds,
            basis_seconds * 1e3,
            rhs(&plain.report),
            rhs(&white.report),
            gap / scale,
            (white.report.cost - plain.report.cost).abs() / plain.report.cost.abs()
        );
    }
    Ok(())
}

/// The best static gain's L-BFGS (a reference the plant computes): the staged tolerances
/// against one stage at the final one, on the same task in this run.
fn static_gain_table(sizes: &[(usize, usize)]) -> Result<()> {
    use timeless_core::lqr::{LqrTask, RiccatiOptimum, StaticOptimum, ONE_STAGE, STAGES};
    println!("## The best static gain (L-BFGS over the adjoint, X0 = I), seed 0: (rtol, atol, improvement that ends the stage) in stages {STAGES:?} against one stage {ONE_STAGE:?}\n");
    println!("| (n, m) | one stage s | iterations | staged s | iterations | speed-up | J_static one stage | staged − one stage (rel.) |");
    println!("|---|---|---|---|---|---|---|---|");
    for &(n, m) in sizes {
        let task = LqrTask::random(n, m, 0)?;
        let riccati = RiccatiOptimum::solve(&task)?;
        let timed = |stages: &[timeless_core::lqr::Stage]| -> Result<(f64, StaticOptimum)> {
            let start = std::time::Instant::now();
            let found = StaticOptimum::solve_in_stages(&task, &riccati, stages)?;
            Ok((start.elapsed().as_secs_f64(), found))
        };
        let (one_s, one) = timed(&ONE_STAGE)?;
        let (staged_s, staged) = timed(&STAGES)?;
        println!(
            "| ({n}, {m}) | {one_s:.2} | {} | {staged_s:.2} | {} | {:.2} | {:.10} | {:.1e} |",
            one.iterations,
            staged.iterations,
            one_s / staged_s,
            one.cost,
            (staged.cost - one.cost) / one.cost
        );
    }
    Ok(())
}

/// The controller's latency compensation: x̂(t + 5 ms) from x(t) by the model over two held
/// commands, per size, against a 10 ms control period.
fn compensation_table(sizes: &[(usize, usize)], reps: usize) -> Result<()> {
    println!("## Latency compensation: one prediction of the state 5 ms ahead over 2 commands (core's Dopri5, rtol 1e-9), median of {reps}\n");
    println!("| (n, m) | median µs | p99 µs | share of a 10 ms control period |");
    println!("|---|---|---|---|");
    for &(n, m) in sizes {
        let s = setup(n, m)?;
        let x: Vec<f64> = s.x0.column(0).iter().copied().collect();
        let history =
            [(0.0, nalgebra::DVector::from_element(m, 0.3)), (0.0025, nalgebra::DVector::from_element(m, -0.2))];
        let mut times = Vec::with_capacity(reps);
        for _ in 0..reps {
            let start = Instant::now();
            let x_hat = timeless_core::eval::latency_cost::predict(&s.model, &x, 0.0, 0.005, &history)?;
            times.push(start.elapsed().as_secs_f64());
            std::hint::black_box(x_hat);
        }
        times.sort_by(f64::total_cmp);
        let p = |q| timeless_core::stats::percentile(&times, q);
        let (p50, p99) = (p(0.5), p(0.99));
        println!("| ({n}, {m}) | {:.1} | {:.1} | {:.2} % |", p50 * 1e6, p99 * 1e6, 100.0 * p50 / 0.01);
    }
    println!();
    Ok(())
}

/// Peak heap bytes of one gradient computed by a freshly built method (its buffers included).
fn first_call_peak<F>(s: &Setup, model: &AffineModel, build: F) -> Result<usize>
where
    F: FnOnce() -> Result<Box<dyn CostGradient>>,
{
    let mut grad = vec![0.0; s.policy.params().len()];
    let base = ALLOCATOR.reset_peak();
    let mut method = build()?;
    let mut closed = ClosedLoopCost::new(model, &s.policy, &s.task.q, &s.task.r, 8, 1.0 / 8.0);
    method.gradient(&mut closed, &s.x0, s.task.horizon, &mut grad)?;
    Ok(ALLOCATOR.peak().saturating_sub(base))
}

fn time_episode(
    s: &Setup,
    model: &AffineModel,
    method: Box<dyn CostGradient + Send>,
    steps: usize,
    reps: usize,
) -> Result<f64> {
    let mut times = Vec::with_capacity(reps);
    let mut step = PolicyStep::new(method, s.policy.params().len(), 0.01);
    for _ in 0..reps {
        let mut policy = s.policy.clone();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let start = Instant::now();
        let spec = s.task.task_spec(0.01)?;
        step.improve(
            model,
            &mut policy,
            &spec,
            StartStates::task(&spec),
            StepBudget { batch: 8, steps, lr: 0.01 },
            &mut rng,
        )?;
        times.push(start.elapsed().as_secs_f64());
    }
    Ok(median(times))
}

/// The dt where DT's time crosses CT's, interpolated in log-log between adjacent measured dt.
fn crossover(rows: &[(f64, f64, f64)]) -> Option<f64> {
    let mut sorted = rows.to_vec();
    sorted.sort_by(|a, b| b.0.total_cmp(&a.0));
    sorted.windows(2).find_map(|w| {
        let (d0, c0, t0) = w[0];
        let (d1, c1, t1) = w[1];
        let (g0, g1) = ((t0 / c0).ln(), (t1 / c1).ln());
        (g0 < 0.0 && g1 >= 0.0).then(|| (d0.ln() + (d1.ln() - d0.ln()) * (-g0 / (g1 - g0))).exp())
    })
}

fn parse_size(s: &str) -> Result<(usize, usize)> {
    let err = || timeless_node::UsageError::new("sizes", format!("`{s}` is not n:m"));
    let (n, m) = s.split_once(':').ok_or_else(err)?;
    Ok((n.trim().parse().map_err(|_| err())?, m.trim().parse().map_err(|_| err())?))
}

/// The task sizes of valid flags (exit 2 naming the first bad one).
fn checked_sizes(args: &BenchArgs) -> Result<Vec<(usize, usize)>> {
    if args.reps == 0 || args.episode_reps == 0 || args.steps == 0 {
        return Err(timeless_node::UsageError::new("reps", "reps, episode-reps and steps must be >= 1").into());
    }
    if let Some(bad) = args.dts.iter().find(|d| !(d.is_finite() && **d > 0.0)) {
        return Err(timeless_node::UsageError::new("dts", format!("{bad} is not > 0")).into());
    }
    args.sizes.iter().map(|s| parse_size(s)).collect()
}

/// Runs the benchmark and prints its tables.
pub fn run(args: &BenchArgs) -> Result<()> {
    let sizes = checked_sizes(args)?;
    if let Some(path) = args.kernel {
        path.select().map_err(|e| timeless_node::UsageError::new("kernel", e.to_string()))?;
    }
    if args.peer {
        return crate::peer::compare(&sizes, args.reps, &args.peer_python);
    }
    if args.estimator {
        return crate::bench_estimator::table(1001);
    }
    if args.swingup {
        return crate::bench_swingup::table(args.episode_reps);
    }
    if args.static_gain {
        return static_gain_table(&sizes);
    }
    compensation_table(&sizes, 1001)?;
    if args.compensation {
        return Ok(());
    }
    let opts = SolveOptions::dopri5_at(Tolerances::LEARNING);
    println!(
        "## One policy-gradient step (batch 8, Dopri5 rtol 1e-6, atol 1e-8), single thread, median of {}\n",
        args.reps
    );
    println!("| (n, m) | method | median ms | fwd steps (acc/rej) | bwd steps | RHS evals fwd+bwd | stored KiB | peak heap KiB |");
    println!("|---|---|---|---|---|---|---|---|");
    for &(n, m) in &sizes {
        let s = setup(n, m)?;
        for (name, method) in [
            ("CT adjoint", &mut AdjointGradient::new(opts) as &mut dyn CostGradient),
            ("CT backprop", &mut BackpropGradient::new(opts)),
        ] {
            let timed = time_gradient(&s, &s.model, method, args.reps)?;
            let (t, r) = (timed.seconds, timed.report);
            let peak = if name == "CT adjoint" {
                first_call_peak(&s, &s.model, || Ok(Box::new(AdjointGradient::new(opts))))?
            } else {
                first_call_peak(&s, &s.model, || Ok(Box::new(BackpropGradient::new(opts))))?
            };
            println!(
                "| ({n}, {m}) | {name} | {:.3} | {}/{} | {} | {} | {:.1} | {:.1} |",
                t * 1e3,
                r.forward.accepted,
                r.forward.rejected,
                r.backward.accepted,
                r.forward.rhs_evals + r.backward.rhs_evals,
                r.stored_bytes as f64 / 1024.0,
                peak as f64 / 1024.0
            );
        }
    }
    whitened_table(&sizes, opts, args.reps)?;
    crate::bench_split::table(&sizes, opts, args.reps)?;
    peak_table(&sizes, &args.dts, opts)?;
    println!(
        "\n## One episode of policy learning ({} steps, batch 8), median of {} runs\n",
        args.steps, args.episode_reps
    );
    println!("| (n, m) | dt | CT ms | DT ms | DT / CT |");
    println!("|---|---|---|---|---|");
    for &(n, m) in &sizes {
        let s = setup(n, m)?;
        let mut rows = Vec::new();
        for &dt in &args.dts {
            let ct = time_episode(&s, &s.model, Box::new(AdjointGradient::new(opts)), args.steps, args.episode_reps)?;
            let zoh = ZohStep::new(&s.task, dt)?;
            let one_step = AffineModel::new(zoh.phi, zoh.gamma);
            let dtt = time_episode(&s, &one_step, Box::new(DiscreteBptt::new(dt)?), args.steps, args.episode_reps)?;
            println!("| ({n}, {m}) | {dt} | {:.2} | {:.2} | {:.2} |", ct * 1e3, dtt * 1e3, dtt / ct);
            rows.push((dt, ct, dtt));
        }
        let by_dt = |d: f64| rows.iter().find(|r| (r.0 - d).abs() < 1e-12).copied();
        if let (Some(fine), Some(coarse)) = (by_dt(0.001), by_dt(0.5)) {
            println!(
                "\n({n}, {m}): CT t(0.001)/t(0.5) = {:.3}; DT t(0.001)/t(0.5) = {:.1}; CT is {:.1}x faster than DT at dt = 0.001",
                fine.1 / coarse.1,
                fine.2 / coarse.2,
                fine.2 / fine.1
            );
        }
        match crossover(&rows) {
            Some(d) => println!("({n}, {m}): CT becomes cheaper than DT below dt ≈ {d:.4} (log-log interpolation)\n"),
            None => println!("({n}, {m}): no crossover between the dt measured\n"),
        }
    }
    Ok(())
}
