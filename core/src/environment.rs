//! The true environment of Algorithm 1: exact ZOH rollouts with irregular control intervals.

use std::collections::HashMap;

use nalgebra::DVector;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::error::Result;
use crate::intervals::IntervalDistribution;
use crate::lqr::{LqrTask, ZohStep};
use crate::model::Transition;

/// The simulated plant: holds each control for its interval and steps exactly.
#[derive(Debug, Clone)]
pub struct Environment {
    /// The true task (the agent only sees its Q, R, T and the reset distribution).
    pub task: LqrTask,
    zoh_cache: HashMap<u64, ZohStep>,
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
        Self { task, zoh_cache: HashMap::new() }
    }

    fn zoh(&mut self, h: f64) -> Result<&ZohStep> {
        if self.zoh_cache.len() > 64 {
            self.zoh_cache.clear();
        }
        let task = &self.task;
        match self.zoh_cache.entry(h.to_bits()) {
            std::collections::hash_map::Entry::Occupied(e) => Ok(e.into_mut()),
            std::collections::hash_map::Entry::Vacant(v) => Ok(v.insert(ZohStep::new(task, h)?)),
        }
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
            let xdot = &self.task.a * &x + &self.task.b * &u;
            let x_next = self.zoh(h)?.apply(&x, &u);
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
