//! `timeless-exp bench --estimator`: what one estimator update costs on the control path.

use std::sync::Arc;
use std::time::Instant;

use anyhow::Result;
use timeless_core::estimate::Sensor;
use timeless_core::estimate::{constant_velocity, Ekf, FilterConfig, HeldModel};
use timeless_core::model::Dynamics;
use timeless_core::ode::{integrate, NoObserver, SolveOptions, Tolerances};
use timeless_core::sim::plants::{FieldDynamics, Pendulum};
use timeless_core::sim::seeds::measure;
use timeless_core::stats::percentile;

use crate::bench_problem::setup;

/// One row: a filter on a model, measured every `dt` with a command held in between.
struct Case {
    name: String,
    model: Box<dyn Dynamics>,
    sensor: Sensor,
    x: Vec<f64>,
    dt: f64,
}

fn cases() -> Result<Vec<Case>> {
    let lqr = setup(8, 8)?;
    let x: Vec<f64> = lqr.x0.column(0).iter().copied().collect();
    let large = setup(64, 8)?;
    let x_large: Vec<f64> = large.x0.column(0).iter().copied().collect();
    let pendulum = || FieldDynamics::new(Arc::new(Pendulum::default()));
    Ok(vec![
        Case {
            name: "LQR (8, 8), learned affine model, full σ = 0.1".into(),
            model: Box::new(lqr.model),
            sensor: Sensor::full(8, 0.1)?,
            x,
            dt: 0.01,
        },
        Case {
            name: "LQR (64, 8), learned affine model, full σ = 0.1".into(),
            model: Box::new(large.model),
            sensor: Sensor::full(64, 0.1)?,
            x: x_large,
            dt: 0.01,
        },
        Case {
            name: "pendulum, true model, full σ = 0.02".into(),
            model: Box::new(pendulum()),
            sensor: Sensor::new(2, vec![0, 1], vec![0.02], vec![true, false])?,
            x: vec![3.0, 0.5],
            dt: 0.02,
        },
        Case {
            name: "pendulum, true model, angle only σ = 0.005".into(),
            model: Box::new(pendulum()),
            sensor: Sensor::new(2, vec![0], vec![0.005], vec![true, false])?,
            x: vec![3.0, 0.5],
            dt: 0.02,
        },
        Case {
            name: "pendulum, model-free prior, angle only".into(),
            model: Box::new(constant_velocity(2, 1, &[(0, 1)])?),
            sensor: Sensor::new(2, vec![0], vec![0.005], vec![true, false])?,
            x: vec![3.0, 0.5],
            dt: 0.02,
        },
    ])
}

/// The bench's k-th command: a bounded, changing input.
fn control(k: usize, m: usize) -> Vec<f64> {
    vec![0.1 * ((k % 7) as f64 - 3.0); m]
}

/// Prints the table: one `measure` (predict over the interval with a command change inside
/// it, then the update) and one `predict_to` 5 ms past the capture, median and p99.
pub fn table(reps: usize) -> Result<()> {
    println!("## State estimator: one update (predict over the interval, a command change inside it, the Kalman update) and one prediction 5 ms ahead, {reps} reps\n");
    println!("| case | interval | update median µs | update p99 µs | predict median µs | predict p99 µs |");
    println!("|---|---|---|---|---|---|");
    for mut case in cases()? {
        let (n, m) = (case.model.n(), case.model.m());
        let opts = SolveOptions::dopri5_at(Tolerances::SIMULATION);
        let mut ekf = Ekf::new(case.sensor.clone(), FilterConfig::new(n, 1e-3), m)?;
        let (mut update, mut predict) = (Vec::with_capacity(reps), Vec::with_capacity(reps));
        for k in 0..reps {
            let t = k as f64 * case.dt;
            // The plant moves under the model itself, so the filter sees consistent data.
            // A command half-way through the interval, as one answering the last capture.
            let (previous, u) = (control(k.saturating_sub(1), m), control(k, m));
            if k > 0 {
                let mut held = HeldModel::new(case.model.as_ref());
                let half = t - 0.5 * case.dt;
                held.hold(&previous);
                integrate(&mut held, &opts, t - case.dt, half, &mut case.x, &mut NoObserver)?;
                held.hold(&u);
                integrate(&mut held, &opts, half, t, &mut case.x, &mut NoObserver)?;
                ekf.command(half, &u);
            }
            let y = measure(&case.sensor, &case.x, 1, 0, k as u64);
            let start = Instant::now();
            ekf.measure(case.model.as_ref(), t, &y)?;
            update.push(start.elapsed().as_secs_f64());
            let start = Instant::now();
            std::hint::black_box(ekf.predict_to(case.model.as_ref(), t + 0.005)?);
            predict.push(start.elapsed().as_secs_f64());
        }
        // The first update only initialises: leave it out.
        update.remove(0);
        for v in [&mut update, &mut predict] {
            v.sort_by(f64::total_cmp);
        }
        let us = |v: &[f64], q| percentile(v, q) * 1e6;
        println!(
            "| {} | {} ms | {:.1} | {:.1} | {:.1} | {:.1} |",
            case.name,
            case.dt * 1e3,
            us(&update, 0.5),
            us(&update, 0.99),
            us(&predict, 0.5),
            us(&predict, 0.99)
        );
        let stats = ekf.stats();
        println!(
            "|  | counts | updates {} | rejected {} | resets {} | skipped {} |",
            stats.updates, stats.rejected, stats.resets, stats.skipped
        );
    }
    println!();
    Ok(())
}
