//! The true cost of a control law on any plant whose dynamics are known: noise-free rollouts
//! from a fixed, seeded set of initial states (no closed form needed).

use std::sync::Arc;

use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::error::Result;
use crate::eval::latency_cost::{score_under_latency, HeldLoop};
use crate::eval::{Evaluate, Evaluation, LatencyScore, References};
use crate::model::AffineModel;
use crate::ode::{integrate, NoObserver, OdeSystem, SolveOptions, Tolerances};
use crate::policy::{ControlLaw, LinearPolicy, Policy};
use crate::sim::latency::Pipeline;
use crate::sim::plants::{infinite_horizon_gain, linearise, FieldSimulator, VectorField};
use crate::sim::simulator::Simulator;
use crate::sim::task::TaskSpec;

/// Segments of [0, T] at whose ends the state deviation is checked.
pub const EVAL_GRID: usize = 300;

/// Evaluates laws by rolling them out on the true dynamics (Dopri5, rtol 1e-8), applied
/// continuously and clipped to the plant's bounds, from `samples` seeded x0 of the task's
/// distribution; the cost is the mean over them.
#[derive(Debug, Clone)]
pub struct RolloutEvaluator {
    field: Arc<dyn VectorField>,
    spec: TaskSpec,
    x0: DMatrix<f64>,
}

/// The batch closed loop (X, c) of a law on the true dynamics.
struct TrueLoop<'a> {
    field: &'a dyn VectorField,
    spec: &'a TaskSpec,
    law: &'a ControlLaw,
    batch: usize,
    u: Vec<f64>,
    scratch: Vec<f64>,
}

impl OdeSystem for TrueLoop<'_> {
    fn dim(&self) -> usize {
        (self.spec.n() + 1) * self.batch
    }
    fn rhs(&mut self, t: f64, y: &[f64], dydt: &mut [f64]) {
        let n = self.spec.n();
        let nb = n * self.batch;
        let (dx, dc) = dydt.split_at_mut(nb);
        for b in 0..self.batch {
            let x = &y[b * n..(b + 1) * n];
            self.law.control_into(t, x, &mut self.u, &mut self.scratch);
            self.spec.clip(&mut self.u);
            self.field.f(x, &self.u, &mut dx[b * n..(b + 1) * n]);
            dc[b] = self.spec.cost.stage(x, &self.u);
        }
    }
}

impl RolloutEvaluator {
    /// A simulated plant's evaluator: its true dynamics and task, 32 initial states from its seed.
    pub fn of_simulator(sim: &FieldSimulator) -> Self {
        Self::new(sim.plant(), sim.spec().clone(), 32, sim.eval_seed())
    }

    /// An evaluator of `spec` on `field` with `samples` x0 drawn from `seed`.
    pub fn new(field: Arc<dyn VectorField>, spec: TaskSpec, samples: usize, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6576_616c_7365_7421);
        let mut x0 = DMatrix::zeros(spec.n(), samples.max(1));
        spec.x0.fill_columns(&mut x0, &mut rng);
        Self { field, spec, x0 }
    }

    /// The evaluation set's initial states (columns).
    pub fn initial_states(&self) -> &DMatrix<f64> {
        &self.x0
    }

    /// The static gain of the true linearisation at the set point (the reference controller).
    pub fn reference_gain(&self) -> Result<DMatrix<f64>> {
        let cost = &self.spec.cost;
        let (a, b) = linearise(&*self.field, cost.x_star.as_slice(), cost.u_star.as_slice());
        infinite_horizon_gain(&a, &b, cost, 10.0)
    }

    fn rollout(&self, law: &ControlLaw) -> Result<Evaluation> {
        let (n, batch) = (self.spec.n(), self.x0.ncols());
        let mut sys = TrueLoop {
            field: &*self.field,
            spec: &self.spec,
            law,
            batch,
            u: vec![0.0; self.spec.m()],
            scratch: Vec::new(),
        };
        let mut y = self.x0.as_slice().to_vec();
        y.resize(sys.dim(), 0.0);
        let mut worst = vec![0.0f64; n];
        let mut succeeded = vec![true; batch];
        let opts = SolveOptions::dopri5_at(Tolerances::EVALUATION);
        let (horizon, cost) = (self.spec.horizon, &self.spec.cost);
        for k in 0..EVAL_GRID {
            let (t0, t1) = (horizon * k as f64 / EVAL_GRID as f64, horizon * (k + 1) as f64 / EVAL_GRID as f64);
            integrate(&mut sys, &opts, t0, t1, &mut y, &mut NoObserver)?;
            let judged = self.spec.success.as_ref().filter(|s| t1 >= (1.0 - s.tail) * horizon - 1e-12);
            for (b, ok) in succeeded.iter_mut().enumerate() {
                for (i, w) in worst.iter_mut().enumerate() {
                    let d = cost.distance(i, y[b * n + i] - cost.x_star[i]);
                    *w = w.max(d);
                    if judged.is_some_and(|s| !(d <= s.tolerance[i])) {
                        *ok = false;
                    }
                }
            }
        }
        let total = y[n * batch..].iter().sum::<f64>() / batch as f64;
        let success_rate =
            self.spec.success.as_ref().map(|_| succeeded.iter().filter(|s| **s).count() as f64 / batch as f64);
        Ok(Evaluation {
            cost: if total.is_finite() { total } else { f64::INFINITY },
            max_deviation: Some(worst),
            success_rate,
        })
    }
}

/// One closed loop on the true dynamics with its control held between deliveries (clipped to
/// the plant's bounds), and the running cost.
struct HeldField<'a> {
    field: &'a dyn VectorField,
    spec: &'a TaskSpec,
    u: Vec<f64>,
}

impl OdeSystem for HeldField<'_> {
    fn dim(&self) -> usize {
        self.spec.n() + 1
    }
    fn rhs(&mut self, _t: f64, y: &[f64], dydt: &mut [f64]) {
        let n = self.spec.n();
        self.field.f(&y[..n], &self.u, &mut dydt[..n]);
        dydt[n] = self.spec.cost.stage(&y[..n], &self.u);
    }
}

impl HeldLoop for HeldField<'_> {
    fn hold(&mut self, u: &[f64]) {
        self.u.copy_from_slice(u);
        self.spec.clip(&mut self.u);
    }
}

impl Evaluate for RolloutEvaluator {
    fn evaluate(&self, law: &ControlLaw) -> Evaluation {
        self.rollout(law).unwrap_or(Evaluation { cost: f64::INFINITY, max_deviation: None, success_rate: None })
    }

    fn references(&self) -> Result<References> {
        let (n, m) = (self.spec.n(), self.spec.m());
        let zero = self.rollout(&ControlLaw::zero(n, m))?.cost;
        // u = u* + K(x − x*) = Kx + (u* − Kx*): an affine policy.
        let k = self.reference_gain()?;
        let cost = &self.spec.cost;
        let k0 = &cost.u_star - &k * &cost.x_star;
        let mut policy = LinearPolicy::zeros(n, m, true)?;
        let params = policy.params_mut();
        params[..m * n].copy_from_slice(k.as_slice());
        params[m * n..].copy_from_slice(k0.as_slice());
        let reference = self.rollout(&ControlLaw::Feedback(Box::new(policy)))?.cost;
        Ok(References { optimum: None, static_optimum: None, zero_cost: Some(zero), reference_cost: Some(reference) })
    }

    fn under_latency(
        &self,
        law: &ControlLaw,
        pipeline: &Pipeline,
        model: Option<&AffineModel>,
    ) -> Option<LatencyScore> {
        let mut sys = HeldField { field: &*self.field, spec: &self.spec, u: vec![0.0; self.spec.m()] };
        score_under_latency(&mut sys, &self.spec, law, pipeline, model).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lqr::LqrTask;
    use crate::sim::task::{InitialDistribution, QuadraticCost};

    #[derive(Debug)]
    struct Linear(LqrTask);
    impl VectorField for Linear {
        fn n(&self) -> usize {
            self.0.n()
        }
        fn m(&self) -> usize {
            self.0.m()
        }
        fn f(&self, x: &[f64], u: &[f64], xdot: &mut [f64]) {
            xdot.copy_from_slice(&self.0.derivative(x, u));
        }
    }

    #[test]
    fn rollouts_of_a_linear_plant_match_the_closed_form_cost() {
        // Many rollouts from N(0, I) estimate E[J] = the Van Loan closed form.
        let task = LqrTask::random(3, 2, 11).unwrap();
        let k = DMatrix::from_fn(2, 3, |i, j| -0.5 * ((i + 2 * j) as f64 % 3.0));
        let exact = crate::lqr::linear_policy_cost(&task, &k);
        let cost = QuadraticCost::at_origin(task.q.clone(), task.r.clone());
        let spec = TaskSpec::new(task.horizon, cost, InitialDistribution::standard_normal(3), 0.01).unwrap();
        let eval = RolloutEvaluator::new(Arc::new(Linear(task)), spec, 4000, 3);
        let mut policy = LinearPolicy::zeros(3, 2, false).unwrap();
        policy.params_mut().copy_from_slice(k.as_slice());
        let got = eval.evaluate(&ControlLaw::Feedback(Box::new(policy))).cost;
        // E[xᵀPx] over 4000 draws: relative standard error of a quadratic form ≈ √(2/4000)·…
        assert!((got - exact).abs() < 0.05 * exact, "{got} vs {exact}");
    }

    #[test]
    fn the_score_under_latency_of_a_linear_plant_matches_the_lqr_one() {
        use crate::eval::latency_cost::cost_under_latency;
        use crate::sim::intervals::IntervalDistribution;
        use crate::sim::latency::Pipeline;
        use crate::sim::latency::{DeliveryPolicy, LatencyDistribution};
        // The generic held loop (any vector field, clipping, set-point cost) against the LQR
        // one on the same draws: the same law, latency and model must give the same numbers.
        let task = LqrTask::random(3, 2, 11).unwrap();
        let k = DMatrix::from_fn(2, 3, |i, j| -0.5 * ((i + 2 * j) as f64 % 3.0));
        let mut policy = LinearPolicy::zeros(3, 2, false).unwrap();
        policy.params_mut().copy_from_slice(k.as_slice());
        let law = ControlLaw::Feedback(Box::new(policy));
        let pipeline = Pipeline {
            capture: IntervalDistribution::consistent(0.01).unwrap(),
            latency: LatencyDistribution::parse("lognormal:0.005,0.5").unwrap(),
            delivery: DeliveryPolicy::Fifo,
        };
        let model = AffineModel::new(task.a.clone() * 0.9, task.b.clone());
        let eval = RolloutEvaluator::new(Arc::new(Linear(task.clone())), task.task_spec(0.01).unwrap(), 1, 0);
        let generic = eval.under_latency(&law, &pipeline, Some(&model)).unwrap();
        let stale = cost_under_latency(&task, &law, &pipeline, None, 64, 0xe3).unwrap();
        let fixed = cost_under_latency(&task, &law, &pipeline, Some(&model), 64, 0xe3).unwrap();
        assert!((generic.cost / stale.mean - 1.0).abs() < 1e-6, "{generic:?} vs {stale:?}");
        assert!((generic.compensated.unwrap() / fixed.mean - 1.0).abs() < 1e-6, "{generic:?} vs {fixed:?}");
        assert!((generic.std_error / stale.std_error - 1.0).abs() < 1e-4);
    }

    #[test]
    fn the_cart_pole_pays_for_latency_and_compensation_with_its_linearisation_pays_less() {
        use crate::sim::intervals::IntervalDistribution;
        use crate::sim::latency::Pipeline;
        use crate::sim::latency::{DeliveryPolicy, LatencyDistribution};
        let plant = crate::sim::plants::CartPole::default();
        let spec = crate::sim::plants::CartPole::balancing_task();
        let eval = RolloutEvaluator::new(Arc::new(plant), spec.clone(), 32, 1);
        let refs = eval.references().unwrap();
        let k = eval.reference_gain().unwrap();
        let mut policy = LinearPolicy::zeros(4, 1, false).unwrap();
        policy.params_mut().copy_from_slice(k.as_slice());
        let law = ControlLaw::Feedback(Box::new(policy));
        let at = |latency: &str| Pipeline {
            capture: IntervalDistribution::consistent(0.01).unwrap(),
            latency: LatencyDistribution::parse(latency).unwrap(),
            delivery: DeliveryPolicy::Fifo,
        };
        let (a, b) = linearise(&plant, spec.cost.x_star.as_slice(), spec.cost.u_star.as_slice());
        let model = AffineModel::new(a, b);
        let fresh = eval.under_latency(&law, &at("const:0"), None).unwrap();
        let late = eval.under_latency(&law, &at("const:0.03"), Some(&model)).unwrap();
        // 100 Hz with no latency is close to acting continuously (the reference's cost, on
        // other x0: within the Monte Carlo error).
        let continuous = refs.reference_cost.unwrap();
        assert!(
            (fresh.cost - continuous).abs() < 4.0 * fresh.std_error + 0.05 * continuous,
            "{fresh:?} vs {continuous}"
        );
        assert!(late.cost > 1.05 * fresh.cost, "30 ms of latency costs: {late:?} vs {fresh:?}");
        // The same x0 and draws (paired). Most of the loss is the first 30 ms, before any frame
        // has arrived, when the pole falls uncontrolled (θ grows by e^{0.03·√(g/l)} ≈ 1.14):
        // no compensation can buy that back. What it can, it does.
        let compensated = late.compensated.unwrap();
        assert!(compensated < 0.98 * late.cost, "compensation bought nothing: {compensated} vs {late:?}");
        assert!(compensated > fresh.cost, "{compensated} vs {fresh:?}");
    }
}
