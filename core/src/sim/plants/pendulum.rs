//! The torque-limited pendulum swing-up: a uniform rod on a pivot with viscous friction, from
//! hanging to upright with a torque too small to lift it directly (Deisenroth & Rasmussen 2011,
//! PILCO's pendulum: m = 1 kg, l = 1 m, b = 0.01 N·m·s, |u| ≤ 2.5 N·m). θ is measured from
//! upright, so the goal is the origin:  (m l²/3) θ̈ = (m g l/2) sin θ − b θ̇ + u.

use nalgebra::{DMatrix, DVector};

use super::VectorField;
use crate::sim::task::{InitialDistribution, QuadraticCost, SuccessCriterion, TaskSpec};

/// Physical parameters. State x = (θ from upright, θ̇); control u = (torque at the pivot, N·m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pendulum {
    /// Gravity (m/s²).
    pub gravity: f64,
    /// Rod mass (kg).
    pub mass: f64,
    /// Rod length (m).
    pub length: f64,
    /// Viscous friction at the pivot (N·m·s).
    pub friction: f64,
    /// The torque limit (N·m): the static torque to hold the rod level is m g l / 2 = 4.9.
    pub u_max: f64,
}

impl Default for Pendulum {
    fn default() -> Self {
        Self { gravity: 9.81, mass: 1.0, length: 1.0, friction: 0.01, u_max: 2.5 }
    }
}

impl Pendulum {
    /// The swing-up task: T = 5 s, dt = 20 ms, x0 = (π, 0) ± 0.1 (hanging), goal upright with
    /// g = 2(1 − cos θ)·1 + 0.01 θ̇² + 0.01 u² (θ periodic: its chord enters the cost), |u| ≤ u_max.
    ///
    /// The rate's weight is small on purpose: a small swing of amplitude A about the bottom
    /// gains A²/2 on the angle and costs q_θ̇·ω²·A²/2 on the rate (ω² = 3g/2l = 14.7), so with
    /// q_θ̇ ≥ 1/ω² ≈ 0.07 pumping energy is uphill until the swing is large, and the only descent
    /// from u = 0 is a constant push that holds the rod 0.5 rad off the bottom. Measured with
    /// q_θ̇ = 0.1: every seed of a bounded MLP trained on the true dynamics stopped there (cost
    /// 18.76 of 20); with 0.01 they pump and swing up.
    pub fn swingup_task(&self) -> TaskSpec {
        let q = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 0.01]));
        let r = DMatrix::from_element(1, 1, 0.01);
        let mut cost = QuadraticCost::at_origin(q, r);
        cost.periodic = vec![true, false];
        let pi = std::f64::consts::PI;
        let x0 = InitialDistribution::Uniform { low: vec![pi - 0.1, -0.1], high: vec![pi + 0.1, 0.1] };
        let mut spec = TaskSpec::new(5.0, cost, x0, 0.02).expect("a valid constant task");
        spec.state_names = vec!["angle".into(), "angular_velocity".into()];
        spec.control_names = vec!["torque".into()];
        spec.u_max = Some(vec![self.u_max]);
        // Swung up: within 0.2 rad of upright over the last 20 % of the horizon.
        spec.success = Some(SuccessCriterion { tolerance: vec![0.2, f64::INFINITY], tail: 0.2 });
        spec
    }

    /// The mechanical energy (m l²/6) θ̇² + (m g l/2) cos θ (zero potential at the pivot).
    pub fn energy(&self, x: &[f64]) -> f64 {
        let (m, l) = (self.mass, self.length);
        m * l * l / 6.0 * x[1] * x[1] + 0.5 * m * self.gravity * l * x[0].cos()
    }
}

impl VectorField for Pendulum {
    fn n(&self) -> usize {
        2
    }
    fn m(&self) -> usize {
        1
    }
    fn f(&self, x: &[f64], u: &[f64], xdot: &mut [f64]) {
        let (m, l) = (self.mass, self.length);
        let inertia = m * l * l / 3.0;
        xdot[0] = x[1];
        xdot[1] = (0.5 * m * self.gravity * l * x[0].sin() - self.friction * x[1] + u[0]) / inertia;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::plants::{linearise, FieldSimulator};
    use crate::sim::simulator::Simulator;

    #[test]
    fn energy_is_conserved_without_friction_or_torque() {
        let plant = Pendulum { friction: 0.0, ..Pendulum::default() };
        let mut sim = FieldSimulator::pendulum_swingup(plant, 0);
        sim.reset(&[3.0, 0.5]);
        let e0 = plant.energy(sim.state());
        let mut lowest = f64::INFINITY;
        for _ in 0..200 {
            sim.advance(0.025).unwrap();
            lowest = lowest.min(sim.state()[0].cos());
            assert!((plant.energy(sim.state()) - e0).abs() < 1e-8, "{} vs {e0}", plant.energy(sim.state()));
        }
        assert!(lowest < -0.99, "it swings through the bottom");
    }

    #[test]
    fn hanging_it_oscillates_at_its_small_angle_frequency_and_upright_it_linearises_as_stated() {
        let plant = Pendulum { friction: 0.0, ..Pendulum::default() };
        // Around θ = π: θ̈ = −(3g/2l) φ for φ = θ − π.
        let omega = (1.5 * plant.gravity / plant.length).sqrt();
        let mut sim = FieldSimulator::pendulum_swingup(plant, 0);
        sim.reset(&[std::f64::consts::PI + 1e-4, 0.0]);
        sim.advance(2.0 * std::f64::consts::PI / omega).unwrap();
        assert!((sim.state()[0] - std::f64::consts::PI - 1e-4).abs() < 1e-8, "{}", sim.state()[0]);
        let (a, b) = linearise(&plant, &[0.0, 0.0], &[0.0]);
        let inertia = plant.mass * plant.length * plant.length / 3.0;
        assert!((a[(1, 0)] - 1.5 * plant.gravity / plant.length).abs() < 1e-5, "{a}");
        assert!((b[(1, 0)] - 1.0 / inertia).abs() < 1e-6, "{b}");
    }

    #[test]
    fn the_torque_cannot_hold_the_rod_level_and_is_clipped() {
        let plant = Pendulum::default();
        assert!(plant.u_max < 0.5 * plant.mass * plant.gravity * plant.length, "it must pump energy");
        let mut sim = FieldSimulator::pendulum_swingup(plant, 0);
        sim.set_control(&[10.0]);
        assert_eq!(sim.control(), &[2.5]);
    }

    #[test]
    fn success_means_upright_at_the_end_hanging_never_is_and_the_upright_lqr_gain_holds_it() {
        use crate::eval::rollout::RolloutEvaluator;
        use crate::eval::Evaluate;
        use crate::policy::{ControlLaw, LinearPolicy, Policy};
        let plant = Pendulum::default();
        let hanging = RolloutEvaluator::new(std::sync::Arc::new(plant), plant.swingup_task(), 8, 0);
        let zero = hanging.evaluate(&ControlLaw::zero(2, 1));
        assert_eq!(zero.success_rate, Some(0.0), "hanging is no success");
        assert!(zero.max_deviation.unwrap()[0] <= std::f64::consts::PI);
        // Started near upright, the LQR gain of the upright linearisation keeps it there.
        let mut near = plant.swingup_task();
        near.x0 = InitialDistribution::Uniform { low: vec![-0.1, -0.1], high: vec![0.1, 0.1] };
        let upright = RolloutEvaluator::new(std::sync::Arc::new(plant), near, 8, 0);
        let mut policy = LinearPolicy::zeros(2, 1, false).unwrap();
        policy.params_mut().copy_from_slice(upright.reference_gain().unwrap().as_slice());
        let held = upright.evaluate(&ControlLaw::Feedback(Box::new(policy)));
        assert_eq!(held.success_rate, Some(1.0), "{held:?}");
        assert!(held.cost < zero.cost);
    }

    #[test]
    fn the_cost_has_no_jump_at_pi_and_matches_the_quadratic_near_upright() {
        let cost = Pendulum::default().swingup_task().cost;
        let pi = std::f64::consts::PI;
        let (a, b) = (cost.stage(&[pi - 1e-9, 0.0], &[0.0]), cost.stage(&[-pi + 1e-9, 0.0], &[0.0]));
        assert!((a - b).abs() < 1e-12 && (a - 4.0).abs() < 1e-9, "{a} {b}");
        assert!((cost.stage(&[2.0 * pi + 0.01, 0.0], &[0.0]) - cost.stage(&[0.01, 0.0], &[0.0])).abs() < 1e-12);
        let small = cost.stage(&[1e-3, 0.0], &[0.0]);
        assert!((small / 1e-6 - 1.0).abs() < 1e-6, "{small}");
    }
}
