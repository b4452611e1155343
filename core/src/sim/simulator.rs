//! The plant simulator: one implementation, used in process by the experiments and over the
//! wire by the plant node. Another simulator is one more type implementing [`Simulator`]; what
//! judges its policies lives in `eval`.

use std::collections::HashMap;

use nalgebra::{DMatrix, DVector};

use crate::error::{positive, Result};
use crate::lqr::{LqrTask, ZohStep};
use crate::sim::task::TaskSpec;

/// A simulator a plant can drive: zero-order hold between control changes.
pub trait Simulator: Send {
    /// The simulator's name (reported in `plant/spec`).
    fn name(&self) -> &str;
    /// The task it declares: cost, horizon, x0 distribution, names, bounds.
    fn spec(&self) -> &TaskSpec;
    /// State dimension n.
    fn n(&self) -> usize {
        self.spec().n()
    }
    /// Control dimension m.
    fn m(&self) -> usize {
        self.spec().m()
    }
    /// Episode horizon T.
    fn horizon(&self) -> f64 {
        self.spec().horizon
    }
    /// Declares another nominal control interval (what perception delivers around).
    fn set_nominal_dt(&mut self, dt: f64);
    /// Starts an episode from x0 with u = 0.
    fn reset(&mut self, x0: &[f64]);
    /// Holds `u` from now on.
    fn set_control(&mut self, u: &[f64]);
    /// Advances by `h` ≥ 0 seconds holding the current control.
    fn advance(&mut self, h: f64) -> Result<()>;
    /// Does ahead of time what a later `advance(h)` will need (a plant that knows its next
    /// intervals calls it while it waits), so that call is cheaper; never changes a result.
    fn prepare(&mut self, _h: f64) {}
    /// The state.
    fn state(&self) -> &[f64];
    /// The control being held.
    fn control(&self) -> &[f64];
    /// ẋ = f(x, u) now.
    fn derivative(&self) -> Vec<f64>;
}

/// ẋ = Ax + Bu stepped exactly by the ZOH exponential of each interval (cached by interval).
///
/// With a time quantum, intervals are whole multiples of it (the remainder carries over) and a
/// step costs at most 40 matrix–vector products by binary powers of exp(M·q), instead of a
/// matrix exponential per event: what a wall-clock plant needs at 1 kHz.
pub struct LqrSimulator {
    task: LqrTask,
    spec: TaskSpec,
    x: DVector<f64>,
    u: DVector<f64>,
    zoh: HashMap<u64, ZohStep>,
    quantum: Option<TimeQuantum>,
}

/// Cached powers exp(M·2^j·q) for quantised exact steps.
struct TimeQuantum {
    q: f64,
    carry: f64,
    powers: Vec<DMatrix<f64>>,
    z: DVector<f64>,
}

impl LqrSimulator {
    /// The simulator of `task` at nominal interval `dt`, stepping each interval exactly.
    pub fn new(task: LqrTask, dt: f64) -> Result<Self> {
        let (n, m) = (task.n(), task.m());
        let spec = task.task_spec(dt)?;
        Ok(Self { x: DVector::zeros(n), u: DVector::zeros(m), task, spec, zoh: HashMap::new(), quantum: None })
    }

    /// Advance time in whole multiples of `q` seconds, the remainder carried to the next step.
    pub fn with_time_quantum(mut self, q: f64) -> Result<Self> {
        positive("time quantum", q)?;
        let (n, m) = (self.task.n(), self.task.m());
        let mut block = DMatrix::zeros(n + m, n + m);
        block.view_mut((0, 0), (n, n)).copy_from(&self.task.a);
        block.view_mut((0, n), (n, m)).copy_from(&self.task.b);
        let mut powers = vec![(block * q).exp()];
        for j in 1..40 {
            let next = &powers[j - 1] * &powers[j - 1];
            powers.push(next);
        }
        self.quantum = Some(TimeQuantum { q, carry: 0.0, powers, z: DVector::zeros(n + m) });
        Ok(self)
    }

    /// The task.
    pub fn task(&self) -> &LqrTask {
        &self.task
    }

    /// The exact step of `task` over `h`, from the cache of the latest intervals or made now.
    fn zoh_step<'a>(zoh: &'a mut HashMap<u64, ZohStep>, task: &LqrTask, h: f64) -> Result<&'a ZohStep> {
        if zoh.len() > 256 && !zoh.contains_key(&h.to_bits()) {
            zoh.clear();
        }
        Ok(match zoh.entry(h.to_bits()) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(v) => v.insert(ZohStep::new(task, h)?),
        })
    }
}

impl Simulator for LqrSimulator {
    fn name(&self) -> &str {
        "lqr"
    }
    fn spec(&self) -> &TaskSpec {
        &self.spec
    }
    fn set_nominal_dt(&mut self, dt: f64) {
        self.spec.dt = dt;
    }
    fn reset(&mut self, x0: &[f64]) {
        self.x.copy_from_slice(x0);
        self.u.fill(0.0);
        if let Some(tq) = &mut self.quantum {
            tq.carry = 0.0;
        }
    }
    fn set_control(&mut self, u: &[f64]) {
        self.u.copy_from_slice(u);
    }
    fn advance(&mut self, h: f64) -> Result<()> {
        if !(h > 0.0) {
            return Ok(());
        }
        if let Some(tq) = &mut self.quantum {
            tq.carry += h;
            let steps = (tq.carry / tq.q).floor() as u64;
            tq.carry -= steps as f64 * tq.q;
            let n = self.x.len();
            tq.z.rows_mut(0, n).copy_from(&self.x);
            tq.z.rows_mut(n, self.u.len()).copy_from(&self.u);
            for (j, power) in tq.powers.iter().enumerate() {
                if steps >> j & 1 == 1 {
                    tq.z = power * &tq.z;
                }
            }
            self.x.copy_from(&tq.z.rows(0, n));
            return Ok(());
        }
        let step = Self::zoh_step(&mut self.zoh, &self.task, h)?;
        self.x = step.apply(&self.x, &self.u);
        Ok(())
    }
    fn prepare(&mut self, h: f64) {
        if h > 0.0 && self.quantum.is_none() {
            // An interval that is not a step's fails again, with its error, in `advance`.
            let _ = Self::zoh_step(&mut self.zoh, &self.task, h);
        }
    }
    fn state(&self) -> &[f64] {
        self.x.as_slice()
    }
    fn control(&self) -> &[f64] {
        self.u.as_slice()
    }
    fn derivative(&self) -> Vec<f64> {
        self.task.derivative(self.x.as_slice(), self.u.as_slice())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantised_steps_match_the_exact_exponential_and_carry_the_remainder() {
        let task = LqrTask::random(4, 2, 1).unwrap();
        let mut exact = LqrSimulator::new(task.clone(), 0.01).unwrap();
        let mut fast = LqrSimulator::new(task, 0.01).unwrap().with_time_quantum(1e-6).unwrap();
        let x0 = [1.0, -0.5, 0.25, 2.0];
        exact.reset(&x0);
        fast.reset(&x0);
        exact.set_control(&[0.3, -0.7]);
        fast.set_control(&[0.3, -0.7]);
        // 0.0123456789 s = 12345 µs + 0.6789 µs carried; then 0.3211 µs more completes a quantum.
        fast.advance(0.012_345_678_9).unwrap();
        exact.advance(0.012_345).unwrap();
        let err = |a: &LqrSimulator, b: &LqrSimulator| {
            a.state().iter().zip(b.state()).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max)
        };
        assert!(err(&fast, &exact) < 1e-10, "{}", err(&fast, &exact));
        fast.advance(0.000_000_321_1 + 1e-12).unwrap();
        exact.advance(0.000_001).unwrap();
        assert!(err(&fast, &exact) < 1e-10, "{}", err(&fast, &exact));
        // A long interval uses many powers.
        fast.advance(0.987_654).unwrap();
        exact.advance(0.987_654).unwrap();
        assert!(err(&fast, &exact) < 1e-8 * exact.state().iter().map(|v| v.abs()).fold(1.0, f64::max));
    }

    #[test]
    fn a_prepared_interval_steps_to_the_same_bits_and_is_not_made_again() {
        let task = LqrTask::random(4, 2, 3).unwrap();
        let mut cold = LqrSimulator::new(task.clone(), 0.01).unwrap();
        let mut warm = LqrSimulator::new(task, 0.01).unwrap();
        for sim in [&mut cold, &mut warm] {
            sim.reset(&[0.5, -1.0, 0.25, 1.5]);
            sim.set_control(&[0.2, -0.4]);
        }
        let intervals = [0.013_1, 0.009_7, 0.011_3];
        for h in intervals {
            warm.prepare(h);
        }
        assert_eq!(warm.zoh.len(), 3);
        for h in intervals {
            cold.advance(h).unwrap();
            warm.advance(h).unwrap();
        }
        assert_eq!(warm.zoh.len(), 3, "advance made a step prepare had made");
        assert_eq!(cold.state(), warm.state());
        warm.prepare(-1.0);
        warm.prepare(0.0);
        assert_eq!(warm.zoh.len(), 3);
    }
}
