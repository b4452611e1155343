//! When observations are delivered: the schedule perception draws for an episode.

use rand::Rng;

use crate::sim::intervals::IntervalDistribution;

/// One delivered sample of a schedule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DueSample {
    /// Observation index within the episode (dropped samples keep their index).
    pub index: u64,
    /// When the plant is sampled.
    pub sample_at: f64,
    /// When the observation is delivered.
    pub deliver_at: f64,
}

/// The delivered samples of an episode of horizon T: deliveries `intervals` apart from t = 0
/// while t < T, each sampled `latency` earlier (not before 0), each dropped with probability
/// `drop` (drawn before its interval).
pub fn draw<R: Rng>(
    intervals: &IntervalDistribution,
    horizon: f64,
    latency: f64,
    drop: f64,
    rng: &mut R,
) -> Vec<DueSample> {
    let (mut t, mut index, mut due) = (0.0, 0u64, Vec::new());
    // Deliveries closer to T than this are the round-off of T/dt, not a sample.
    let end = horizon * (1.0 - 1e-9);
    while t < end {
        let dropped = drop > 0.0 && rng.random::<f64>() < drop;
        if !dropped {
            due.push(DueSample { index, sample_at: (t - latency).max(0.0), deliver_at: t });
        }
        index += 1;
        t += intervals.sample(rng);
    }
    due
}
