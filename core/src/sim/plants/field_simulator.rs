//! Any plant given by its true dynamics, behind the [`Simulator`] trait: Dopri5 (rtol 1e-9)
//! between control changes.

use std::sync::Arc;

use super::{Acrobot, CartPole, Pendulum, VectorField};
use crate::error::Result;
use crate::ode::{integrate, NoObserver, OdeSystem, SolveOptions, Tolerances};
use crate::sim::simulator::Simulator;
use crate::sim::task::TaskSpec;

/// ẋ = f(x, u) with u held, as an ODE.
struct HeldControl<'a> {
    field: &'a dyn VectorField,
    u: &'a [f64],
}

impl OdeSystem for HeldControl<'_> {
    fn dim(&self) -> usize {
        self.field.n()
    }
    fn rhs(&mut self, _t: f64, y: &[f64], dydt: &mut [f64]) {
        self.field.f(y, self.u, dydt);
    }
}

/// A plant's true dynamics and its task, simulated.
#[derive(Debug)]
pub struct FieldSimulator {
    field: Arc<dyn VectorField>,
    name: &'static str,
    spec: TaskSpec,
    x: Vec<f64>,
    u: Vec<f64>,
    eval_seed: u64,
}

impl FieldSimulator {
    /// `field` on `spec`, named `name` (the wire's `simulator`); its evaluation set is drawn
    /// from `eval_seed`.
    pub fn new(field: Arc<dyn VectorField>, name: &'static str, spec: TaskSpec, eval_seed: u64) -> Self {
        let (n, m) = (field.n(), field.m());
        Self { field, name, spec, x: vec![0.0; n], u: vec![0.0; m], eval_seed }
    }

    /// The cart-pole balancing upright ([`CartPole::balancing_task`]).
    pub fn cartpole(plant: CartPole, eval_seed: u64) -> Self {
        Self::new(Arc::new(plant), "cartpole", CartPole::balancing_task(), eval_seed)
    }

    /// The force-limited cart-pole swung up from hanging ([`CartPole::swingup_task`]).
    pub fn cartpole_swingup(plant: CartPole, eval_seed: u64) -> Self {
        let spec = plant.swingup_task();
        Self::new(Arc::new(plant), "cartpole-swingup", spec, eval_seed)
    }

    /// The torque-limited pendulum swung up from hanging ([`Pendulum::swingup_task`]).
    pub fn pendulum_swingup(plant: Pendulum, eval_seed: u64) -> Self {
        let spec = plant.swingup_task();
        Self::new(Arc::new(plant), "pendulum-swingup", spec, eval_seed)
    }

    /// The torque-limited acrobot swung up from hanging ([`Acrobot::swingup_task`]).
    pub fn acrobot_swingup(plant: Acrobot, eval_seed: u64) -> Self {
        let spec = plant.swingup_task();
        Self::new(Arc::new(plant), "acrobot-swingup", spec, eval_seed)
    }

    /// The true dynamics (what an evaluator rolls out).
    pub fn plant(&self) -> Arc<dyn VectorField> {
        self.field.clone()
    }

    /// The seed of the evaluation set of initial states.
    pub fn eval_seed(&self) -> u64 {
        self.eval_seed
    }
}

impl Simulator for FieldSimulator {
    fn name(&self) -> &str {
        self.name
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
    }
    fn set_control(&mut self, u: &[f64]) {
        self.u.copy_from_slice(u);
        self.spec.clip(&mut self.u);
    }
    fn advance(&mut self, h: f64) -> Result<()> {
        if !(h > 0.0) {
            return Ok(());
        }
        let mut sys = HeldControl { field: &*self.field, u: &self.u };
        integrate(&mut sys, &SolveOptions::dopri5_at(Tolerances::SIMULATION), 0.0, h, &mut self.x, &mut NoObserver)?;
        Ok(())
    }
    fn state(&self) -> &[f64] {
        &self.x
    }
    fn control(&self) -> &[f64] {
        &self.u
    }
    fn derivative(&self) -> Vec<f64> {
        let mut xdot = vec![0.0; self.field.n()];
        self.field.f(&self.x, &self.u, &mut xdot);
        xdot
    }
}
