//! What an agent may know about any plant's task: the quadratic cost around a set point, the
//! horizon, the initial-state distribution, names and bounds. The plant publishes it as
//! `plant/spec`; the learner plans with it.

use nalgebra::DMatrix;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

pub use crate::cost::QuadraticCost;
use crate::error::{all_finite, positive, CoreError, Result};
use crate::lqr::LqrTask;

impl LqrTask {
    /// What a plant of this task declares: its cost at the origin, T, x0 ~ N(0, I), nominal `dt`.
    pub fn task_spec(&self, dt: f64) -> Result<TaskSpec> {
        let cost = QuadraticCost::at_origin(self.q.clone(), self.r.clone());
        TaskSpec::new(self.horizon, cost, InitialDistribution::standard_normal(self.n()), dt)
    }
}

/// The distribution the plant draws each episode's x0 from.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum InitialDistribution {
    /// x0 = mean + std ⊙ z, z ~ N(0, I).
    Normal {
        /// Mean.
        mean: Vec<f64>,
        /// Per-component standard deviation.
        std: Vec<f64>,
    },
    /// x0_i ~ U[low_i, high_i], independently.
    Uniform {
        /// Lower bounds.
        low: Vec<f64>,
        /// Upper bounds.
        high: Vec<f64>,
    },
}

impl InitialDistribution {
    /// N(0, I) in n dimensions (the LQR task's).
    pub fn standard_normal(n: usize) -> Self {
        Self::Normal { mean: vec![0.0; n], std: vec![1.0; n] }
    }

    /// The dimension.
    pub fn n(&self) -> usize {
        match self {
            Self::Normal { mean, .. } => mean.len(),
            Self::Uniform { low, .. } => low.len(),
        }
    }

    /// Checks lengths and ranges, naming the bad field.
    pub fn validate(&self, n: usize) -> Result<()> {
        let (a, b, names) = match self {
            Self::Normal { mean, std } => (mean, std, ("x0 mean", "x0 std")),
            Self::Uniform { low, high } => (low, high, ("x0 low", "x0 high")),
        };
        if a.len() != n || b.len() != n {
            return Err(CoreError::InvalidDimension { field: "x0", reason: format!("expected {n} components") });
        }
        all_finite(names.0, a)?;
        all_finite(names.1, b)?;
        let ok = match self {
            Self::Normal { std, .. } => std.iter().all(|s| *s >= 0.0),
            Self::Uniform { low, high } => low.iter().zip(high).all(|(l, h)| l <= h),
        };
        if !ok {
            return Err(CoreError::InvalidDimension { field: names.1, reason: "std < 0 or high < low".into() });
        }
        Ok(())
    }

    /// One draw of component `i`.
    fn draw_component<R: Rng>(&self, i: usize, rng: &mut R) -> f64 {
        match self {
            Self::Normal { mean, std } => {
                let z: f64 = StandardNormal.sample(rng);
                // With mean 0 and std 1 this is z exactly: the LQR task's draws are unchanged.
                mean[i] + std[i] * z
            }
            Self::Uniform { low, high } => low[i] + (high[i] - low[i]) * rng.random::<f64>(),
        }
    }

    /// One x0.
    pub fn sample<R: Rng>(&self, rng: &mut R) -> Vec<f64> {
        (0..self.n()).map(|i| self.draw_component(i, rng)).collect()
    }

    /// Fills every column of `x0` (n×B) with a draw.
    pub fn fill_columns<R: Rng>(&self, x0: &mut DMatrix<f64>, rng: &mut R) {
        let n = x0.nrows();
        for (k, v) in x0.iter_mut().enumerate() {
            *v = self.draw_component(k % n, rng);
        }
    }
}

/// Everything a plant declares about its task.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskSpec {
    /// Episode horizon T.
    pub horizon: f64,
    /// The stage cost.
    pub cost: QuadraticCost,
    /// The x0 distribution.
    pub x0: InitialDistribution,
    /// The nominal control interval.
    pub dt: f64,
    /// One name per state component.
    pub state_names: Vec<String>,
    /// One name per control component.
    pub control_names: Vec<String>,
    /// |u_i| ≤ u_max_i: the plant clips commands to it (`None`: unbounded).
    pub u_max: Option<Vec<f64>>,
    /// The operating region |x_i − x*_i| ≤ region_i where the task lives (the pole is up);
    /// outside it the plant has failed. Local (affine) models are fitted on samples inside it.
    /// `None`: everywhere.
    pub region: Option<Vec<f64>>,
    /// When a rollout of the evaluation counts as a success (`None`: the task has no such notion).
    pub success: Option<SuccessCriterion>,
}

/// A rollout succeeds when every coordinate stays within its tolerance of the set point (an
/// angle's distance on the circle) over the last `tail` of the horizon.
#[derive(Debug, Clone, PartialEq)]
pub struct SuccessCriterion {
    /// |x_i − x*_i| ≤ tolerance_i (n; +∞: any).
    pub tolerance: Vec<f64>,
    /// The fraction of the horizon, at its end, over which it must hold (0 < tail ≤ 1).
    pub tail: f64,
}

impl TaskSpec {
    /// A spec with generic names (x0…, u0…) and no bounds.
    pub fn new(horizon: f64, cost: QuadraticCost, x0: InitialDistribution, dt: f64) -> Result<Self> {
        let (n, m) = (cost.n(), cost.m());
        let spec = Self {
            horizon,
            cost,
            x0,
            dt,
            state_names: (0..n).map(|i| format!("x{i}")).collect(),
            control_names: (0..m).map(|i| format!("u{i}")).collect(),
            u_max: None,
            region: None,
            success: None,
        };
        spec.validate()?;
        Ok(spec)
    }

    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<()> {
        positive("horizon", self.horizon)?;
        positive("dt", self.dt)?;
        self.cost.validate()?;
        let (n, m) = (self.n(), self.m());
        self.x0.validate(n)?;
        if self.state_names.len() != n || self.control_names.len() != m {
            return Err(CoreError::InvalidDimension { field: "names", reason: format!("expected {n} and {m}") });
        }
        if let Some(region) = &self.region {
            if region.len() != n || !region.iter().all(|v| *v > 0.0) {
                return Err(CoreError::InvalidDimension { field: "region", reason: format!("{n} entries > 0") });
            }
        }
        if let Some(u_max) = &self.u_max {
            if u_max.len() != m || !u_max.iter().all(|v| *v > 0.0) {
                return Err(CoreError::InvalidDimension { field: "u_max", reason: format!("{m} entries > 0") });
            }
        }
        Ok(())
    }

    /// State dimension n.
    pub fn n(&self) -> usize {
        self.cost.n()
    }

    /// Control dimension m.
    pub fn m(&self) -> usize {
        self.cost.m()
    }

    /// Whether `x` is inside the operating region.
    pub fn in_region(&self, x: &[f64]) -> bool {
        self.region
            .as_ref()
            .is_none_or(|r| x.iter().zip(self.cost.x_star.iter()).zip(r).all(|((x, s), b)| (x - s).abs() <= *b))
    }

    /// Clips `u` to the bounds, if any.
    pub fn clip(&self, u: &mut [f64]) {
        if let Some(u_max) = &self.u_max {
            for (v, hi) in u.iter_mut().zip(u_max) {
                *v = v.clamp(-hi, *hi);
            }
        }
    }
}
