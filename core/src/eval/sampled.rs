//! The expected cost of a static gain acting through a zero-order hold at random intervals: what
//! a policy really costs when it is sampled at the intervals perception delivers.

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{CoreError, Result};
use crate::eval::expected::Estimate;
use crate::lqr::{gramian_integral, LqrTask, ZohStep};
use crate::sim::intervals::IntervalDistribution;

/// One interval's exact ZOH step and its cost Gramian ∫₀ʰ e^{Mᵀs} diag(Q, R) e^{Ms} ds (both
/// independent of the gain, so they are computed once).
#[derive(Debug, Clone)]
struct Held {
    step: ZohStep,
    gramian: DMatrix<f64>,
}

impl Held {
    fn new(task: &LqrTask, h: f64, m_block: &DMatrix<f64>, weight: &DMatrix<f64>) -> Result<Self> {
        Ok(Self { step: ZohStep::new(task, h)?, gramian: gramian_integral(m_block, weight, h) })
    }
}

/// E[J] of u = K x(t_k) held between samples whose intervals come from a distribution, x0 ~
/// N(0, I), by `sequences` interval sequences over [0, T] (the last interval clipped at T). Each
/// sequence's cost is exact: J = tr P₀ with P_k = [I; K]ᵀ W(h_k) [I; K] + Φ_cl(h_k)ᵀ P_{k+1} Φ_cl(h_k).
/// The intervals are drawn from a pool of `pool` draws of the distribution (each with its
/// exponentials computed once), so a gain costs matrix products only.
#[derive(Debug, Clone)]
pub struct SampledIntervalsCost {
    n: usize,
    pool: Vec<Held>,
    /// Per sequence: pool indices in time order, and the clipped last interval.
    sequences: Vec<(Vec<usize>, Option<Held>)>,
}

impl SampledIntervalsCost {
    /// Draws `sequences` sequences (≥ 2) from a pool of `pool` intervals of `intervals`.
    pub fn new(
        task: &LqrTask,
        intervals: &IntervalDistribution,
        sequences: usize,
        pool: usize,
        seed: u64,
    ) -> Result<Self> {
        if sequences < 2 || pool == 0 {
            return Err(CoreError::InvalidDimension {
                field: "sequences",
                reason: "need >= 2 sequences and a pool".into(),
            });
        }
        let (n, m) = (task.n(), task.m());
        let mut m_block = DMatrix::zeros(n + m, n + m);
        m_block.view_mut((0, 0), (n, n)).copy_from(&task.a);
        m_block.view_mut((0, n), (n, m)).copy_from(&task.b);
        let mut weight = DMatrix::zeros(n + m, n + m);
        weight.view_mut((0, 0), (n, n)).copy_from(&task.q);
        weight.view_mut((n, n), (m, m)).copy_from(&task.r);
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5a4d_706c_6564);
        let lengths: Vec<f64> = (0..pool).map(|_| intervals.sample(&mut rng)).collect();
        let held = lengths.iter().map(|&h| Held::new(task, h, &m_block, &weight)).collect::<Result<Vec<_>>>()?;
        let mut drawn = Vec::with_capacity(sequences);
        for _ in 0..sequences {
            let (mut t, mut order) = (0.0, Vec::new());
            let tail = loop {
                let j = rng.random_range(0..pool);
                if t + lengths[j] >= task.horizon {
                    let rest = task.horizon - t;
                    break (rest > 1e-12 * task.horizon)
                        .then(|| Held::new(task, rest, &m_block, &weight))
                        .transpose()?;
                }
                t += lengths[j];
                order.push(j);
            };
            drawn.push((order, tail));
        }
        Ok(Self { n, pool: held, sequences: drawn })
    }

    /// The mean over the sequences of the exact cost of the gain `k` (m×n), and its standard error.
    pub fn cost(&self, k: &DMatrix<f64>) -> Estimate {
        let n = self.n;
        let mut lift = DMatrix::zeros(n + k.nrows(), n);
        lift.view_mut((0, 0), (n, n)).fill_with_identity();
        lift.view_mut((n, 0), (k.nrows(), n)).copy_from(k);
        let closed = |held: &Held| (&held.step.phi + &held.step.gamma * k, lift.transpose() * &held.gramian * &lift);
        let per_pool: Vec<(DMatrix<f64>, DMatrix<f64>)> = self.pool.iter().map(closed).collect();
        let costs: Vec<f64> = self
            .sequences
            .iter()
            .map(|(order, tail)| {
                let mut p = match tail {
                    Some(held) => closed(held).1,
                    None => DMatrix::zeros(n, n),
                };
                for &j in order.iter().rev() {
                    let (phi, cost) = &per_pool[j];
                    p = cost + phi.transpose() * p * phi;
                }
                let j = p.trace();
                if j.is_finite() {
                    j
                } else {
                    f64::INFINITY
                }
            })
            .collect();
        let count = costs.len() as f64;
        let mean = costs.iter().sum::<f64>() / count;
        let var = costs.iter().map(|c| (c - mean).powi(2)).sum::<f64>() / (count - 1.0);
        Estimate { mean, std_error: (var / count).sqrt() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lqr::{sampled_data_cost, RiccatiOptimum, StaticOptimum};
    use crate::sim::intervals::IntervalKind;

    #[test]
    fn with_consistent_intervals_it_is_the_sampled_data_cost_and_spread_costs_more() {
        let task = LqrTask::random(4, 2, 3).unwrap();
        let k = StaticOptimum::solve(&task, &RiccatiOptimum::solve(&task).unwrap()).unwrap().gain;
        let fixed =
            SampledIntervalsCost::new(&task, &IntervalDistribution::consistent(0.05).unwrap(), 4, 8, 1).unwrap();
        let exact = sampled_data_cost(&task, &k, 0.05).unwrap();
        let est = fixed.cost(&k);
        assert!((est.mean / exact - 1.0).abs() < 1e-9 && est.std_error < 1e-9 * exact, "{est:?} vs {exact}");
        // Intervals U[dt/e, dt·e] with e = 4 at dt = 0.05: longer holds on average, and random.
        let spread = IntervalDistribution::new(IntervalKind::Uniform, 0.05, 4.0).unwrap();
        let random = SampledIntervalsCost::new(&task, &spread, 64, 128, 1).unwrap().cost(&k);
        assert!(random.std_error > 0.0 && random.mean > exact, "{random:?} vs {exact}");
    }
}
