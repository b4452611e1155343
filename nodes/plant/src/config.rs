//! Flags of the plant node.

use clap::{Args, ValueEnum};
use timeless_node::{CommonArgs, UsageError};

/// The simulators the plant node can run (the seam for another one).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SimulatorArg {
    /// ẋ = Ax + Bu from `LqrTask::random(n, m, seed)`, stepped exactly.
    Lqr,
    /// The classical cart-pole balancing upright (x = cart position, pole angle, their rates;
    /// u = force), integrated by Dopri5; T = 3 s, dt = 20 ms (docs/plant-contract.md).
    Cartpole,
    /// A torque-limited rod swung up from hanging (x = angle from upright, its rate; u =
    /// torque, |u| ≤ 2.5 N·m, less than it takes to hold the rod level); T = 5 s, dt = 20 ms,
    /// the angle periodic in the cost. Linear feedback cannot solve it.
    PendulumSwingup,
    /// The cart-pole swung up from hanging (|u| ≤ 10 N: it must pump), the pole angle periodic
    /// in the cost, the track ±2.4 m a cost rather than a wall; T = 5 s, dt = 20 ms.
    CartpoleSwingup,
    /// Two links hanging from a passive shoulder, swung up to both upright by a torque at the
    /// elbow (|u| ≤ 4 N·m, less than it takes to hold the second link level), each link's
    /// angle from upright periodic in the cost; T = 5 s, dt = 20 ms.
    AcrobotSwingup,
}

/// Flags of the plant node.
#[derive(Debug, Clone, Args)]
pub struct PlantConfig {
    /// Connection, namespace and clock.
    #[command(flatten)]
    pub common: CommonArgs,
    /// The simulator.
    #[arg(long, value_enum, default_value = "lqr")]
    pub simulator: SimulatorArg,
    /// LQR: state dimension n.
    #[arg(long, default_value_t = 8)]
    pub n: usize,
    /// LQR: control dimension m.
    #[arg(long, default_value_t = 8)]
    pub m: usize,
    /// Task seed (LQR: `LqrTask::random(n, m, seed)`; cart-pole: its evaluation set); x0 of
    /// episode e is drawn from (seed, e).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Nominal control interval dt, declared in plant/spec (default: the simulator's, 10 ms for
    /// LQR, 20 ms for the cart-pole). Perception delivers around it.
    #[arg(long)]
    pub dt: Option<f64>,
    /// Do not evaluate the learner's policies (a fleet's robots other than robot 0: one
    /// evaluation per update is enough, and each costs a core).
    #[arg(long)]
    pub skip_eval: bool,
    /// Wall clock: rate of plant/state publications (Hz).
    #[arg(long, default_value_t = 1000.0)]
    pub state_rate: f64,
}

impl PlantConfig {
    /// Checks every value, naming the first bad one.
    pub fn validate(&self) -> Result<(), UsageError> {
        if self.n == 0 {
            return Err(UsageError::new("n", "must be at least 1"));
        }
        if self.m == 0 {
            return Err(UsageError::new("m", "must be at least 1"));
        }
        if let Some(dt) = self.dt.filter(|dt| !(dt.is_finite() && *dt > 0.0)) {
            return Err(UsageError::new("dt", format!("{dt} (must be > 0)")));
        }
        if !(self.state_rate.is_finite() && self.state_rate > 0.0) {
            return Err(UsageError::new("state-rate", format!("{} (must be > 0)", self.state_rate)));
        }
        Ok(())
    }
}
