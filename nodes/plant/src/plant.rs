//! The `Plant` trait — what another simulator implements — and the LQR plant.

use std::collections::HashMap;
use std::sync::{Arc, Condvar, Mutex};

use anyhow::Result;
use nalgebra::{DMatrix, DVector};
use timeless_core::evaluate::evaluate_policy;
use timeless_core::lqr::{time_varying_gain_cost, LqrTask, RiccatiOptimum, StaticOptimum, ZohStep};
use timeless_node::ControlLaw;

/// The optimum, the best static gain's cost and J(u = 0), for normalising evaluations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct References {
    /// J*.
    pub optimum: f64,
    /// The best static linear gain's cost.
    pub static_optimum: f64,
    /// J(u = 0).
    pub zero_cost: f64,
}

/// A simulator the plant node can drive: zero-order hold between commands.
pub trait Plant: Send {
    /// The simulator's name (reported in `plant/spec`).
    fn name(&self) -> &str;
    /// State dimension.
    fn n(&self) -> usize;
    /// Control dimension.
    fn m(&self) -> usize;
    /// Episode horizon T.
    fn horizon(&self) -> f64;
    /// The stage cost's Q and R.
    fn cost(&self) -> (&DMatrix<f64>, &DMatrix<f64>);
    /// Starts an episode from x0 with u = 0.
    fn reset(&mut self, x0: &[f64]);
    /// Holds `u` from now on.
    fn set_control(&mut self, u: &[f64]);
    /// Advances by `h` seconds holding the current control.
    fn advance(&mut self, h: f64) -> Result<()>;
    /// The state.
    fn state(&self) -> &[f64];
    /// The control being held.
    fn control(&self) -> &[f64];
    /// ẋ = f(x, u) now.
    fn derivative(&self) -> Vec<f64>;
    /// The true expected cost of a control law, if this simulator can compute it.
    fn evaluate(&self, law: &ControlLaw) -> Option<f64>;
    /// A handle that yields the normalising references (blocking until computed) without
    /// holding the plant: the LQR references take ≈ 15 s for (64, 8).
    fn references(&self) -> ReferencesHandle;
}

/// Waits for references computed in the background.
#[derive(Debug, Clone)]
pub struct ReferencesHandle(Arc<(Mutex<Option<References>>, Condvar)>);

impl ReferencesHandle {
    /// Blocks until the references are known (at most two minutes).
    pub fn wait(&self) -> Option<References> {
        let (lock, ready) = &*self.0;
        let guard = lock.lock().ok()?;
        let (guard, _) = ready.wait_timeout_while(guard, std::time::Duration::from_secs(120), |r| r.is_none()).ok()?;
        *guard
    }
}

/// ẋ = Ax + Bu from `LqrTask::random(n, m, seed)`, stepped exactly by the ZOH exponential.
pub struct LqrPlant {
    task: LqrTask,
    x: DVector<f64>,
    u: DVector<f64>,
    zoh: HashMap<u64, ZohStep>,
    refs: Arc<(Mutex<Option<References>>, Condvar)>,
    /// Wall clock: time advances in whole quanta (the rest is carried), by binary powers of
    /// exp(M·quantum), M = [[A, B], [0, 0]]: ≤ 40 matrix–vector products instead of one matrix
    /// exponential per event.
    quantum: Option<TimeQuantum>,
}

/// Cached powers exp(M·2^j·q) for quantised exact steps.
struct TimeQuantum {
    q: f64,
    carry: f64,
    powers: Vec<DMatrix<f64>>,
    z: DVector<f64>,
}

impl LqrPlant {
    /// The plant of task (n, m, seed); its references are computed on a background thread.
    pub fn new(n: usize, m: usize, seed: u64) -> Result<Self> {
        let task = LqrTask::random(n, m, seed)?;
        let refs = Arc::new((Mutex::new(None), Condvar::new()));
        let (task_bg, refs_bg) = (task.clone(), refs.clone());
        std::thread::spawn(move || {
            // The references are bookkeeping: never let them take a core from the control loop.
            // SAFETY: setpriority on this thread's own tid; no memory is touched.
            unsafe {
                let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
                libc::setpriority(libc::PRIO_PROCESS, tid, 19);
            }
            let computed = RiccatiOptimum::solve(&task_bg).and_then(|ric| {
                let st = StaticOptimum::solve(&task_bg, &ric)?;
                Ok(References { optimum: ric.cost, static_optimum: st.cost, zero_cost: task_bg.zero_cost() })
            });
            match computed {
                Ok(r) => {
                    *refs_bg.0.lock().expect("references lock") = Some(r);
                    refs_bg.1.notify_all();
                }
                Err(e) => tracing::error!("computing the task's references failed: {e}"),
            }
        });
        Ok(Self { x: DVector::zeros(n), u: DVector::zeros(m), task, zoh: HashMap::new(), refs, quantum: None })
    }

    /// Advance time in whole multiples of `q` seconds (the remainder carries over), for cheap
    /// exact steps of arbitrary real-time intervals.
    pub fn with_time_quantum(mut self, q: f64) -> Result<Self> {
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
}

impl Plant for LqrPlant {
    fn name(&self) -> &str {
        "lqr"
    }
    fn n(&self) -> usize {
        self.task.n()
    }
    fn m(&self) -> usize {
        self.task.m()
    }
    fn horizon(&self) -> f64 {
        self.task.horizon
    }
    fn cost(&self) -> (&DMatrix<f64>, &DMatrix<f64>) {
        (&self.task.q, &self.task.r)
    }
    fn reset(&mut self, x0: &[f64]) {
        self.x = DVector::from_column_slice(x0);
        self.u.fill(0.0);
        if let Some(tq) = &mut self.quantum {
            tq.carry = 0.0;
        }
    }
    fn set_control(&mut self, u: &[f64]) {
        self.u.copy_from_slice(u);
    }
    fn advance(&mut self, h: f64) -> Result<()> {
        if h <= 0.0 {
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
        if self.zoh.len() > 256 {
            self.zoh.clear();
        }
        let task = &self.task;
        let step = match self.zoh.entry(h.to_bits()) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(v) => v.insert(ZohStep::new(task, h)?),
        };
        self.x = step.apply(&self.x, &self.u);
        Ok(())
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
    fn evaluate(&self, law: &ControlLaw) -> Option<f64> {
        evaluate_on(&self.task, law)
    }
    fn references(&self) -> ReferencesHandle {
        ReferencesHandle(self.refs.clone())
    }
}

/// The true expected cost of a control law on an LQR task, applied continuously.
pub fn evaluate_on(task: &LqrTask, law: &ControlLaw) -> Option<f64> {
    match law {
        ControlLaw::Feedback(p) => Some(evaluate_policy(task, &**p)),
        ControlLaw::TimeVarying { knots, gains } => time_varying_gain_cost(task, &mut |t, k| {
            k.copy_from(&timeless_node::interpolate_gain(knots, gains, t));
        })
        .ok(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantised_steps_match_the_exact_exponential_and_carry_the_remainder() {
        let mut exact = LqrPlant::new(4, 2, 1).unwrap();
        let mut fast = LqrPlant::new(4, 2, 1).unwrap().with_time_quantum(1e-6).unwrap();
        let x0 = [1.0, -0.5, 0.25, 2.0];
        exact.reset(&x0);
        fast.reset(&x0);
        exact.set_control(&[0.3, -0.7]);
        fast.set_control(&[0.3, -0.7]);
        // 0.0123456789 s = 12345 µs + 0.6789 µs carried; then 0.3211 µs more completes a quantum.
        fast.advance(0.012_345_678_9).unwrap();
        exact.advance(0.012_345).unwrap();
        let err = |a: &LqrPlant, b: &LqrPlant| {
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
}
