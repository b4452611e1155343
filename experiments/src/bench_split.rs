//! Where a CT gradient's time goes: the products' multiply-adds (counted by the kernels), their
//! time at the kernel's own rate measured in the same run, and the rest (solver, dense output,
//! adjoint bookkeeping, elementwise work).

use std::time::Instant;

use anyhow::Result;
use nalgebra::DMatrix;
use timeless_core::gradient::AdjointGradient;
use timeless_core::kernels::{self, KernelPath};
use timeless_core::ode::SolveOptions;

use crate::bench_problem::{setup, time_gradient, time_whitened_gradient};
use crate::results::median;

/// Multiply-adds per second of one (n×n)·(n×8) product on this thread, median of 41 runs of
/// 200 products each (the adjoint's dominant shape: A·X and Q·X).
fn kernel_rate(n: usize) -> f64 {
    let a = DMatrix::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 11) as f64 / 11.0);
    let x = DMatrix::from_fn(n, 8, |i, j| ((i + j) % 5) as f64 / 5.0);
    let mut y = DMatrix::zeros(n, 8);
    let times = (0..41).map(|_| {
        let start = Instant::now();
        for _ in 0..200 {
            kernels::gemm(1.0, &a, &x, 0.0, &mut y);
        }
        start.elapsed().as_secs_f64()
    });
    let seconds = median(times.collect::<Vec<_>>());
    std::hint::black_box(&y);
    (200 * n * n * 8) as f64 / seconds
}

/// Prints the table for the sizes given (CT adjoint, batch 8, `opts`).
pub fn table(sizes: &[(usize, usize)], opts: SolveOptions, reps: usize) -> Result<()> {
    let path = KernelPath::detected();
    let compiled: Vec<&str> = KernelPath::compiled().iter().map(|p| p.name()).collect();
    println!("\n## Where a CT adjoint step goes (kernel path {} of {compiled:?}): the plain step, and whitened as the learner takes it\n", path.name());
    println!("| (n, m) | step | median ms | RHS evals | products' multiply-adds (M) | kernel rate (G/s, n×n·n×8) | in products (ms, at that rate) | elsewhere (ms) | products' share |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for &(n, m) in sizes {
        let s = setup(n, m)?;
        let plain = time_gradient(&s, &s.model, &mut AdjointGradient::new(opts), reps)?;
        let (white, _) = time_whitened_gradient(&s, &mut AdjointGradient::new(opts), reps)?;
        let rate = kernel_rate(n);
        for (step, timed) in [("plain", plain), ("whitened", white)] {
            let fmas = timed.multiply_adds as f64;
            let (total, in_products) = (timed.seconds, fmas / rate);
            let r = timed.report;
            println!(
                "| ({n}, {m}) | {step} | {:.3} | {} | {:.2} | {:.1} | {:.3} | {:.3} | {:.0} % |",
                total * 1e3,
                r.forward.rhs_evals + r.backward.rhs_evals,
                fmas / 1e6,
                rate / 1e9,
                in_products * 1e3,
                (total - in_products) * 1e3,
                100.0 * in_products / total
            );
        }
    }
    Ok(())
}
