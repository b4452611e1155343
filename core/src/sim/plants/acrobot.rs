//! The acrobot swing-up: two links on a passive shoulder, torque only at the elbow, from
//! hanging to both links upright (Spong, "The swing up control problem for the Acrobot", IEEE
//! Control Systems 1995; the parameters of Sutton & Barto's and Gymnasium's Acrobot-v1:
//! m₁ = m₂ = 1 kg, l₁ = l₂ = 1 m, centres of mass at 0.5 m, I₁ = I₂ = 1 kg·m² about them).
//! With θ₁ measured from upright (Gymnasium's θ₁ − π) and θ₂ relative to the first link,
//! q = (θ₁, θ₂):
//!
//!   M(q) q̈ + C(q, q̇) + G(q) = (0, u),
//!   M = [[d₁, d₂], [d₂, m₂lc₂² + I₂]],  d₁ = m₁lc₁² + m₂(l₁² + lc₂² + 2l₁lc₂ cos θ₂) + I₁ + I₂,
//!   d₂ = m₂(lc₂² + l₁lc₂ cos θ₂) + I₂,
//!   C = (−m₂l₁lc₂ sin θ₂ (θ̇₂² + 2θ̇₁θ̇₂), m₂l₁lc₂ sin θ₂ θ̇₁²),
//!   G = ∂V/∂q,  V = (m₁lc₁ + m₂l₁) g cos θ₁ + m₂lc₂ g cos(θ₁ + θ₂).
//!
//! The state carries each link's own angle from upright, x = (θ₁, φ = θ₁ + θ₂, θ̇₁, φ̇), so
//! that the task's chord cost 2(1 − cos θ₁) + 2(1 − cos φ) is the tip's depth below the top
//! (l₁ = l₂): with the relative θ₂ in the cost, bending the elbow, which pumping needs, cost
//! more from hanging, and the reference on the true dynamics never left the bottom (measured:
//! 19.99 against 20.03 for doing nothing).
//!
//! Gymnasium also clips the rates (4π, 9π rad/s) and takes three discrete torques; neither is
//! physics and neither is here: the torque is continuous, |u| ≤ u_max.

use nalgebra::{DMatrix, DVector};

use super::VectorField;
use crate::sim::task::{InitialDistribution, QuadraticCost, SuccessCriterion, TaskSpec};

/// Physical parameters. State x = (θ₁, φ: the first and second links' angles from upright, θ̇₁,
/// φ̇); control u = (torque at the elbow, N·m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Acrobot {
    /// Gravity (m/s²).
    pub gravity: f64,
    /// Link masses (kg).
    pub mass: [f64; 2],
    /// Length of the first link (m); the second's only sets where its mass sits.
    pub length: f64,
    /// Distances of the links' centres of mass from their joints (m).
    pub centre: [f64; 2],
    /// Moments of inertia of the links about their centres (kg·m²).
    pub inertia: [f64; 2],
    /// The torque limit (N·m): holding the second link level takes m₂ lc₂ g = 4.9.
    pub u_max: f64,
}

impl Default for Acrobot {
    fn default() -> Self {
        Self { gravity: 9.8, mass: [1.0, 1.0], length: 1.0, centre: [0.5, 0.5], inertia: [1.0, 1.0], u_max: 4.0 }
    }
}

impl Acrobot {
    /// The swing-up task: T = 5 s, dt = 20 ms, x0 = both links hanging (θ₁ = π ± 0.1, φ = π ±
    /// 0.1, rates ±0.1), goal both upright with g = 2(1 − cos θ₁) + 2(1 − cos φ) + 0.01 (θ̇₁² +
    /// φ̇²) + 0.01 u² (both angles periodic), |u| ≤ u_max; swung up: |θ₁|, |φ| < 0.2 over the last
    /// 20 %.
    pub fn swingup_task(&self) -> TaskSpec {
        let q = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 1.0, 0.01, 0.01]));
        let r = DMatrix::from_element(1, 1, 0.01);
        let mut cost = QuadraticCost::at_origin(q, r);
        cost.periodic = vec![true, true, false, false];
        let pi = std::f64::consts::PI;
        let x0 = InitialDistribution::Uniform {
            low: vec![pi - 0.1, pi - 0.1, -0.1, -0.1],
            high: vec![pi + 0.1, pi + 0.1, 0.1, 0.1],
        };
        let mut spec = TaskSpec::new(5.0, cost, x0, 0.02).expect("a valid constant task");
        spec.state_names = ["link1_angle", "link2_angle", "link1_rate", "link2_rate"].map(String::from).to_vec();
        spec.control_names = vec!["elbow_torque".into()];
        spec.u_max = Some(vec![self.u_max]);
        spec.success = Some(SuccessCriterion { tolerance: vec![0.2, 0.2, f64::INFINITY, f64::INFINITY], tail: 0.2 });
        spec
    }

    /// The mass matrix M(θ₂) as (d₁, d₂, d₃ = m₂lc₂² + I₂).
    fn mass_matrix(&self, theta2: f64) -> (f64, f64, f64) {
        let ([m1, m2], l1, [c1, c2], [i1, i2]) = (self.mass, self.length, self.centre, self.inertia);
        let cos2 = theta2.cos();
        let d1 = m1 * c1 * c1 + m2 * (l1 * l1 + c2 * c2 + 2.0 * l1 * c2 * cos2) + i1 + i2;
        let d2 = m2 * (c2 * c2 + l1 * c2 * cos2) + i2;
        (d1, d2, m2 * c2 * c2 + i2)
    }

    /// The mechanical energy ½ q̇ᵀM q̇ + V (zero potential at the shoulder's height) of a state.
    pub fn energy(&self, x: &[f64]) -> f64 {
        let (t1, t2, w1, w2) = relative(x);
        let (d1, d2, d3) = self.mass_matrix(t2);
        let kinetic = 0.5 * d1 * w1 * w1 + d2 * w1 * w2 + 0.5 * d3 * w2 * w2;
        let ([m1, m2], l1, [c1, c2], g) = (self.mass, self.length, self.centre, self.gravity);
        kinetic + (m1 * c1 + m2 * l1) * g * t1.cos() + m2 * c2 * g * (t1 + t2).cos()
    }
}

/// Spong's coordinates (θ₁, θ₂, θ̇₁, θ̇₂) of a state (θ₁, φ, θ̇₁, φ̇).
fn relative(x: &[f64]) -> (f64, f64, f64, f64) {
    (x[0], x[1] - x[0], x[2], x[3] - x[2])
}

impl VectorField for Acrobot {
    fn n(&self) -> usize {
        4
    }
    fn m(&self) -> usize {
        1
    }
    fn f(&self, x: &[f64], u: &[f64], xdot: &mut [f64]) {
        let ([m1, m2], l1, [c1, c2], g) = (self.mass, self.length, self.centre, self.gravity);
        let (t1, t2, w1, w2) = relative(x);
        let (d1, d2, d3) = self.mass_matrix(t2);
        let sin2 = t2.sin();
        let coupling = m2 * l1 * c2 * sin2;
        // Right-hand sides of M q̈ = τ − C − G.
        let gravity2 = -m2 * c2 * g * (t1 + t2).sin();
        let gravity1 = -(m1 * c1 + m2 * l1) * g * t1.sin() + gravity2;
        let r1 = coupling * (w2 * w2 + 2.0 * w1 * w2) - gravity1;
        let r2 = u[0] - coupling * w1 * w1 - gravity2;
        let det = d1 * d3 - d2 * d2;
        let (a1, a2) = ((d3 * r1 - d2 * r2) / det, (d1 * r2 - d2 * r1) / det);
        xdot[0] = w1;
        xdot[1] = w1 + w2;
        xdot[2] = a1;
        xdot[3] = a1 + a2;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::plants::{linearise, FieldSimulator};
    use crate::sim::simulator::Simulator;

    #[test]
    fn energy_is_conserved_without_torque() {
        let plant = Acrobot::default();
        let mut sim = FieldSimulator::acrobot_swingup(plant, 0);
        sim.reset(&[2.0, 1.0, 0.5, -1.0]);
        let e0 = plant.energy(sim.state());
        for _ in 0..200 {
            sim.advance(0.025).unwrap();
            assert!((plant.energy(sim.state()) - e0).abs() < 1e-7, "{} vs {e0}", plant.energy(sim.state()));
        }
    }

    /// Hanging, both links at rest is an equilibrium; upright, the linearisation's gravity
    /// terms are M⁻¹ times the potential's Hessian and the torque enters through M⁻¹'s second
    /// column (Spong's linearisation, in q = (θ₁, θ₂)), seen through the change to each link's
    /// own angle: q_abs = P q with P = [[1, 0], [1, 1]].
    #[test]
    fn hanging_is_an_equilibrium_and_upright_it_linearises_as_stated() {
        let plant = Acrobot::default();
        let pi = std::f64::consts::PI;
        let mut xdot = [0.0; 4];
        plant.f(&[pi, pi, 0.0, 0.0], &[0.0], &mut xdot);
        assert!(xdot.iter().all(|v| v.abs() < 1e-12), "{xdot:?}");
        let (a, b) = linearise(&plant, &[0.0; 4], &[0.0]);
        let (d1, d2, d3) = plant.mass_matrix(0.0);
        let det = d1 * d3 - d2 * d2;
        let minv = DMatrix::from_row_slice(2, 2, &[d3 / det, -d2 / det, -d2 / det, d1 / det]);
        let ([m1, m2], l1, [c1, c2], g) = (plant.mass, plant.length, plant.centre, plant.gravity);
        // −∂²V/∂q² at the top: [[(m1c1 + m2l1)g + m2c2g, m2c2g], [m2c2g, m2c2g]].
        let (h11, h12) = ((m1 * c1 + m2 * l1) * g + m2 * c2 * g, m2 * c2 * g);
        let stiffness = DMatrix::from_row_slice(2, 2, &[h11, h12, h12, h12]);
        let p = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 1.0, 1.0]);
        let p_inv = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, -1.0, 1.0]);
        let (gravity, torque) = (&p * &minv * stiffness * p_inv, &p * minv.column(1));
        for i in 0..2 {
            for j in 0..2 {
                assert!(
                    (a[(2 + i, j)] - gravity[(i, j)]).abs() < 1e-5,
                    "A[{}, {j}] = {} vs {}",
                    2 + i,
                    a[(2 + i, j)],
                    gravity[(i, j)]
                );
                assert_eq!(a[(i, 2 + j)], if i == j { 1.0 } else { 0.0 }, "the angles' rates");
            }
            assert!((b[(2 + i, 0)] - torque[i]).abs() < 1e-6, "{b}");
        }
    }

    /// The cost's angles are the links' own: hanging costs 8, and the first link up with the
    /// second hanging costs 4 whatever the elbow's bend says.
    #[test]
    fn the_cost_reads_each_links_angle_from_upright() {
        let task = Acrobot::default().swingup_task();
        let pi = std::f64::consts::PI;
        let stage = |x: [f64; 4]| task.cost.stage(&x, &[0.0]);
        assert!((stage([pi, pi, 0.0, 0.0]) - 8.0).abs() < 1e-12);
        assert!((stage([0.0, pi, 0.0, 0.0]) - 4.0).abs() < 1e-12);
        assert!(stage([0.0, 0.0, 0.0, 0.0]).abs() < 1e-12);
    }

    #[test]
    fn the_torque_cannot_hold_the_second_link_level_and_is_clipped() {
        let plant = Acrobot::default();
        assert!(plant.u_max < plant.mass[1] * plant.centre[1] * plant.gravity, "it must pump energy");
        let mut sim = FieldSimulator::acrobot_swingup(plant, 0);
        sim.set_control(&[10.0]);
        assert_eq!(sim.control(), &[plant.u_max]);
    }
}
