//! The classical cart-pole (Barto, Sutton & Anderson 1983; Florian 2007's corrected equations
//! without friction), integrated by core's Dopri5: balancing upright, or swung up from hanging.

use nalgebra::DMatrix;

use super::VectorField;
use crate::sim::task::{InitialDistribution, QuadraticCost, SuccessCriterion, TaskSpec};

/// Physical parameters. State x = (cart position p, pole angle θ from upright, ṗ, θ̇); control
/// u = (horizontal force on the cart, N).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CartPole {
    /// Gravity (m/s²).
    pub gravity: f64,
    /// Cart mass (kg).
    pub cart_mass: f64,
    /// Pole mass (kg), uniform rod.
    pub pole_mass: f64,
    /// Half the pole's length (m): the pivot-to-centre-of-mass distance.
    pub half_length: f64,
}

impl Default for CartPole {
    fn default() -> Self {
        Self { gravity: 9.81, cart_mass: 1.0, pole_mass: 0.1, half_length: 0.5 }
    }
}

impl CartPole {
    /// The balancing task: T = 3 s, dt = 20 ms, g = xᵀ diag(1, 10, 0.1, 0.1) x + 0.1 u²,
    /// x0 ~ U[−0.1, 0.1]⁴ (m, rad, m/s, rad/s), |u| ≤ 30 N, operating region |p| ≤ 2.4 m,
    /// |θ| ≤ 0.5 rad, |ṗ|, |θ̇| ≤ 5.
    pub fn balancing_task() -> TaskSpec {
        let q = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![1.0, 10.0, 0.1, 0.1]));
        let r = DMatrix::from_element(1, 1, 0.1);
        let x0 = InitialDistribution::Uniform { low: vec![-0.1; 4], high: vec![0.1; 4] };
        let mut spec = TaskSpec::new(3.0, QuadraticCost::at_origin(q, r), x0, 0.02).expect("a valid constant task");
        spec.state_names =
            ["cart_position", "pole_angle", "cart_velocity", "pole_angular_velocity"].map(String::from).to_vec();
        spec.control_names = vec!["force".into()];
        spec.u_max = Some(vec![30.0]);
        // Upright: |θ| ≤ 0.5 rad (sin θ within 4 % of θ), the cart within ±2.4 m as in Gym.
        spec.region = Some(vec![2.4, 0.5, 5.0, 5.0]);
        spec
    }

    /// The swing-up task: the pole starts hanging (θ = π ± 0.1, the rest ± 0.05), the force is
    /// bounded by |u| ≤ 10 N (the cart's acceleration ≤ 9.1 m/s², so the pole must be pumped
    /// up in swings), T = 5 s, dt = 20 ms, g = 2(1 − cos θ)·1 + xᵀ diag(0.5, ·, 0.01, 0.01) x
    /// + 0.001 u², θ periodic in the cost. The track is a cost, not a wall: the cart may leave
    /// ±2.4 m (nothing stops the episode), it pays 0.5 p² there, and a policy that does is not
    /// a success. Swung up: |θ| < 0.2 rad and |p| < 2.4 m over the last 20 % of the horizon.
    pub fn swingup_task(&self) -> TaskSpec {
        let q = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![0.5, 1.0, 0.01, 0.01]));
        let r = DMatrix::from_element(1, 1, 0.001);
        let mut cost = QuadraticCost::at_origin(q, r);
        cost.periodic = vec![false, true, false, false];
        let pi = std::f64::consts::PI;
        let x0 = InitialDistribution::Uniform {
            low: vec![-0.05, pi - 0.1, -0.05, -0.05],
            high: vec![0.05, pi + 0.1, 0.05, 0.05],
        };
        let mut spec = TaskSpec::new(5.0, cost, x0, 0.02).expect("a valid constant task");
        spec.state_names =
            ["cart_position", "pole_angle", "cart_velocity", "pole_angular_velocity"].map(String::from).to_vec();
        spec.control_names = vec!["force".into()];
        spec.u_max = Some(vec![10.0]);
        spec.success = Some(SuccessCriterion { tolerance: vec![2.4, 0.2, f64::INFINITY, f64::INFINITY], tail: 0.2 });
        spec
    }
}

impl VectorField for CartPole {
    fn n(&self) -> usize {
        4
    }
    fn m(&self) -> usize {
        1
    }
    fn f(&self, x: &[f64], u: &[f64], xdot: &mut [f64]) {
        let (theta, p_dot, theta_dot) = (x[1], x[2], x[3]);
        let (s, c) = theta.sin_cos();
        let total = self.cart_mass + self.pole_mass;
        let ml = self.pole_mass * self.half_length;
        let temp = (u[0] + ml * theta_dot * theta_dot * s) / total;
        let theta_acc =
            (self.gravity * s - c * temp) / (self.half_length * (4.0 / 3.0 - self.pole_mass * c * c / total));
        let p_acc = temp - ml * theta_acc * c / total;
        xdot[0] = p_dot;
        xdot[1] = theta_dot;
        xdot[2] = p_acc;
        xdot[3] = theta_acc;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::plants::FieldSimulator;
    use crate::sim::simulator::Simulator;

    #[test]
    fn energy_is_conserved_without_force() {
        // No friction and no force: E = ½(M+m)ṗ² + m l ṗ θ̇ cos θ + ½(4/3) m l² θ̇² + m g l cos θ.
        let cp = CartPole::default();
        let energy = |x: &[f64]| {
            let (m, l, total) = (cp.pole_mass, cp.half_length, cp.cart_mass + cp.pole_mass);
            0.5 * total * x[2] * x[2]
                + m * l * x[2] * x[3] * x[1].cos()
                + 0.5 * (4.0 / 3.0) * m * l * l * x[3] * x[3]
                + m * cp.gravity * l * x[1].cos()
        };
        let mut sim = FieldSimulator::cartpole(cp, 0);
        sim.reset(&[0.0, 0.3, 0.2, -0.1]);
        let e0 = energy(sim.state());
        let mut lowest = 0.0f64;
        for _ in 0..100 {
            sim.advance(0.03).unwrap();
            lowest = lowest.max(sim.state()[1].abs());
            assert!((energy(sim.state()) - e0).abs() < 1e-7, "{} vs {e0}", energy(sim.state()));
        }
        assert!(lowest > 3.0, "the unforced pole falls through the bottom, reached {lowest}");
    }

    #[test]
    fn a_hanging_pole_oscillates_at_its_small_angle_frequency() {
        // Around θ = π with the cart free: ω² = g / (l (4/3 − m cos²/(M+m))) (the linearisation).
        let cp = CartPole::default();
        let total = cp.cart_mass + cp.pole_mass;
        let omega = (cp.gravity / (cp.half_length * (4.0 / 3.0 - cp.pole_mass / total))).sqrt();
        let mut sim = FieldSimulator::cartpole(cp, 0);
        sim.reset(&[0.0, std::f64::consts::PI + 1e-4, 0.0, 0.0]);
        let period = 2.0 * std::f64::consts::PI / omega;
        sim.advance(period).unwrap();
        assert!((sim.state()[1] - std::f64::consts::PI - 1e-4).abs() < 1e-7, "{}", sim.state()[1]);
    }

    #[test]
    fn the_swing_up_starts_hanging_with_its_angle_periodic_and_a_force_too_small_to_lift_it_at_once() {
        let cp = CartPole::default();
        let mut sim = FieldSimulator::cartpole_swingup(cp, 0);
        let spec = sim.spec().clone();
        assert_eq!(spec.cost.periodic, vec![false, true, false, false]);
        let x0 = spec.x0.sample(&mut <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3));
        assert!((x0[1] - std::f64::consts::PI).abs() <= 0.1, "{x0:?}");
        // Full force one way for 1 s from hanging: the pole swings but does not come up.
        sim.reset(&[0.0, std::f64::consts::PI, 0.0, 0.0]);
        sim.set_control(&[100.0]);
        assert_eq!(sim.control(), &[10.0]);
        let mut closest = std::f64::consts::PI;
        for _ in 0..50 {
            sim.advance(0.02).unwrap();
            let angle = sim.state()[1].rem_euclid(2.0 * std::f64::consts::PI);
            closest = closest.min(angle.min(2.0 * std::f64::consts::PI - angle));
        }
        assert!(closest > 1.0, "one push brought the pole within {closest} rad of upright");
    }

    #[test]
    fn commands_are_clipped_to_the_declared_bound() {
        let mut sim = FieldSimulator::cartpole(CartPole::default(), 0);
        sim.set_control(&[100.0]);
        assert_eq!(sim.control(), &[30.0]);
    }
}
