//! The true environment of Algorithm 1: exact ZOH rollouts with irregular control intervals.

use nalgebra::DVector;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::error::Result;
use crate::intervals::IntervalDistribution;
use crate::lqr::LqrTask;
use crate::model::Transition;
use crate::simulator::{LqrSimulator, Simulator};

/// The simulated plant: holds each control for its interval and steps exactly.
#[derive(Debug, Clone)]
pub struct Environment {
    /// The true task (the agent only sees its Q, R, T and the reset distribution).
    pub task: LqrTask,
    sim: LqrSimulatorBox,
}

/// The simulator, boxed so the environment stays `Debug` and `Clone`.
struct LqrSimulatorBox(LqrSimulator);

impl std::fmt::Debug for LqrSimulatorBox {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("LqrSimulator")
    }
}

impl Clone for LqrSimulatorBox {
    fn clone(&self) -> Self {
        Self(LqrSimulator::new(self.0.task().clone()))
    }
}

/// What one episode of data collection saw.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Rollout {
    /// The observed transitions.
    pub transitions: Vec<Transition>,
    /// The stage cost integrated along the way (left Riemann sum, for logging).
    pub cost: f64,
}

impl Environment {
    /// An environment simulating `task`.
    pub fn new(task: LqrTask) -> Self {
        let sim = LqrSimulatorBox(LqrSimulator::new(task.clone()));
        Self { task, sim }
    }

    /// Rolls out one episode from x0 ~ N(0, I): at each decision time t the agent's
    /// `act(t, x)` is held for an interval drawn from `intervals` (clipped at T).
    pub fn rollout<R: Rng>(
        &mut self,
        intervals: &IntervalDistribution,
        act: &mut dyn FnMut(f64, &DVector<f64>) -> DVector<f64>,
        rng: &mut R,
    ) -> Result<Rollout> {
        let n = self.task.n();
        let horizon = self.task.horizon;
        let mut x = DVector::from_fn(n, |_, _| StandardNormal.sample(rng));
        let mut t = 0.0;
        let mut out = Rollout::default();
        // Intervals shorter than this at the end of the horizon are dropped (round-off of T/dt).
        let tail = 1e-9 * horizon;
        while horizon - t > tail {
            let h = intervals.sample(rng).min(horizon - t);
            let u = act(t, &x);
            let sim = &mut self.sim.0;
            sim.reset(x.as_slice());
            sim.set_control(u.as_slice());
            let xdot = DVector::from_vec(sim.derivative());
            sim.advance(h)?;
            let x_next = DVector::from_column_slice(sim.state());
            out.cost += self.task.stage_cost(x.as_slice(), u.as_slice()) * h;
            out.transitions.push(Transition {
                t,
                h,
                x: x.as_slice().to_vec(),
                u: u.as_slice().to_vec(),
                xdot: xdot.as_slice().to_vec(),
                x_next: x_next.as_slice().to_vec(),
            });
            x = x_next;
            t += h;
        }
        Ok(out)
    }
}
